"""Shared helpers of the benchmark scripts: where results go and which machine made them."""
from __future__ import annotations

import json
import os
import platform
import time


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count()}


def save(name: str, data: dict) -> str:
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", f"{name}.json")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(dict(data, machine=machine(), date=time.strftime("%Y-%m-%d %H:%M")), f, indent=2)
    return path

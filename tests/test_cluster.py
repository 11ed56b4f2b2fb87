"""A real two-node Ray cluster on loopback: the second node's processes in a mount namespace of their own with a
private tmpfs over the scratch directory (so it shares no disk with the driver but storage), its raylet killed
with SIGKILL while its job runs. The campaign finishes from storage, and every job's rows equal a local run's."""

from __future__ import annotations

import contextlib
import filecmp
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

pytestmark = pytest.mark.slow

JOB = [
    "--envs", "Pendulum-v1", "--algos", "td3", "--seeds", "0-3", "--split-seeds", "--steps", "2000",
    "--warmup", "200", "--eval-every", "200", "--eval-episodes", "1", "--batch-size", "16",
    "--buffer-size", "1000", "--hidden", "16,16", "--no-tensorboard", "--no-progress",
]  # fmt: skip


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _mnt(pid) -> str | None:
    try:
        return os.readlink(f"/proc/{pid}/ns/mnt")
    except OSError:
        return None


def _procs_in(ns: str) -> list[tuple[int, str]]:
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        if _mnt(pid) == ns:
            try:
                out.append((int(pid), open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode()))
            except OSError:
                pass
    return out


def _kill_session(session: str, namespaces: list) -> None:
    """SIGKILL the processes, in these mount namespaces, whose command lines name this Ray session directory."""
    for ns in namespaces:
        for pid, cmd in _procs_in(ns):
            if session in cmd and pid != os.getpid():
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)


def _ray_logs(session: str, tail: int = 20) -> str:
    """The last lines of every error log Ray wrote below its session directory: why a start failed."""
    out = []
    for root, _, files in os.walk(session):
        for name in sorted(f for f in files if f.endswith((".err", ".out", ".log"))):
            with contextlib.suppress(OSError):
                lines = open(os.path.join(root, name), errors="replace").read().splitlines()[-tail:]
                if lines:
                    out.append(f"--- {name}\n" + "\n".join(lines))
    return "\n".join(out)


def _can_isolate() -> bool:
    if not sys.platform.startswith("linux") or shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs tmpfs /mnt"], capture_output=True)
    return probe.returncode == 0


def test_a_killed_node_s_job_resumes_elsewhere_from_storage_with_the_same_rows(tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("pyarrow")
    if not _can_isolate():
        pytest.skip("needs unshare -m and tmpfs mounts (Linux, CAP_SYS_ADMIN)")
    ray_bin = os.path.join(os.path.dirname(sys.executable), "ray")
    storage, scratch = tmp_path / "storage", tmp_path / "scratch"
    scratch.mkdir()
    # Ray 2.61 starts a head only with a token (a machine's ~/.ray/auth_token exists only once some Ray ran
    # there): the cluster's own, shared by its nodes and the driver, as docs/cluster.md tells a user.
    env = dict(
        os.environ, COOPAC_SCRATCH=str(scratch), RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_TOKEN=secrets.token_hex(32)
    )
    second, ns, sessions = None, None, []
    try:
        for attempt in range(3):  # a free port can be taken before the head binds it (other tests start Rays)
            port = _free_port()
            address = f"127.0.0.1:{port}"
            session = tempfile.mkdtemp(prefix="cr", dir="/tmp")  # short: Ray's socket paths live below it
            sessions.append(session)
            common = ["--num-cpus", "1", "--node-ip-address", "127.0.0.1", "--disable-usage-stats", "--temp-dir",
                      session]  # fmt: skip
            head = [ray_bin, "start", "--head", "--port", str(port), "--include-dashboard", "false", *common]
            started = subprocess.run(head, env=env, capture_output=True, text=True, timeout=180)
            if started.returncode == 0:
                break
            why = f"head start {attempt + 1}: exit {started.returncode}\n{started.stderr[-3000:]}\n{_ray_logs(session)}"
            print(why)
            _kill_session(session, [_mnt(os.getpid())])
        assert started.returncode == 0, "the head node did not start in three tries; the last:\n" + why
        node = f"mount -t tmpfs tmpfs {scratch} && exec {ray_bin} start --address {address} {' '.join(common)} --block"
        second_log = open(tmp_path / "second-node.log", "w")  # its start's output, for a failure's message
        second = subprocess.Popen(["unshare", "-m", "sh", "-c", node], env=env, stdout=second_log, stderr=second_log)
        time.sleep(3)
        ns = _mnt(second.pid)
        assert ns is not None and ns != _mnt(os.getpid())
        sweep = [sys.executable, "-m", "coopac", "sweep", *JOB, "--backend", "ray", "--ray-address", address]
        driver = subprocess.Popen(
            [*sweep, "--storage", str(storage), "--retries", "3"],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        killed, deadline = None, time.time() + 400
        while killed is None and time.time() < deadline and driver.poll() is None:
            for _, cmd in _procs_in(ns):
                if "coopac train" in cmd and "--mirror" in cmd:
                    job = cmd.split(".sweep/configs/")[1].split(".json")[0] if "--config" in cmd else None
                    name = job or cmd.split("--resume ")[1].split()[0]
                    seed = name.rsplit("__s", 1)[-1] if job else name.rstrip("/").rsplit("seed", 1)[-1]
                    latest = storage / "Pendulum-v1" / "td3" / f"seed{seed}" / "checkpoint" / "latest"
                    if latest.exists():
                        raylet = [p for p, c in _procs_in(ns) if "raylet" in c.split(" ")[0]]
                        os.kill(raylet[0], signal.SIGKILL)
                        killed = (seed, latest.read_text().strip())
                        break
            time.sleep(0.1)
        out, _ = driver.communicate(timeout=600)
        node_log = (tmp_path / "second-node.log").read_text()[-3000:]
        assert killed is not None, f"no job ran on the second node: {out}\nits start:\n{node_log}"
        print(f"killed the second node's raylet while seed {killed[0]} ran (storage at {killed[1]})\n" + out)
        assert driver.returncode == 0 and "4/4 jobs done, 0 failed" in out, out
    finally:  # this cluster's processes only (their command lines name its session directory): not other Rays
        for session in sessions:
            _kill_session(session, [_mnt(os.getpid())] + ([ns] if ns else []))
        if second is not None:
            second.kill()
            second.wait()
            second_log.close()
        for session in sessions:
            shutil.rmtree(session, ignore_errors=True)
    segments = [
        json.loads(line) for line in open(storage / "Pendulum-v1" / "td3" / f"seed{killed[0]}" / "segments.jsonl")
    ]
    print("its segments:", [(s["node"][:8], s["first_step"], s["last_step"], s["end"]) for s in segments])
    resumed = [s for s in segments if s["first_step"] > 0]
    assert resumed and resumed[-1]["first_step"] >= int(killed[1].split("-")[1]), segments
    assert len({s.get("node") for s in segments}) >= 2, segments  # it ran on two nodes
    local = subprocess.run(
        [sys.executable, "-m", "coopac", "sweep", *JOB, "--out", str(tmp_path / "local"), "--workers", "2", "--pin",
         "off"],
        env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert local.returncode == 0, local.stdout + local.stderr
    for seed in range(4):
        rel = os.path.join("Pendulum-v1", "td3", f"seed{seed}")
        assert (storage / rel / "done.json").exists()
        assert filecmp.cmp(storage / rel / "metrics.csv", tmp_path / "local" / rel / "metrics.csv", shallow=False)
        print(f"seed {seed}: metrics.csv from storage == local run's (cmp)")
    left = [os.path.join(r, f) for r, _, files in os.walk(scratch) for f in files if ".sweep" not in r]
    assert left == [], left  # nothing stays only on the head's scratch (the second node's was its tmpfs)

"""coopac's version, in a module of its own: what records it (config.json, segments, checkpoints) imports it
from here, below everything, while the package root sits above what it re-exports (``coopac.load_policy``)."""

__version__ = "0.1.0"

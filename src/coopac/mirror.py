"""Run directories on storage: a path (a shared disk) or any URI ``pyarrow.fs`` opens (``s3://``, ``gs://``,
``hdfs://``, ``file://``), the filesystem layer Ray's own ``storage_path`` uses.

A job trains in a node-local directory; ``push`` copies each seed directory to storage at every checkpoint
and at the end, ``pull`` restores it before a job (re)starts anywhere. Each file is uploaded whole (under a
temporary name, then moved into place), in an order that keeps storage resumable if the upload stops at any
file::

    config.json -> replay/undo.bin -> replay/transitions.npy -> metrics, timing, segments, tb
    -> checkpoint/step-<new>, best -> checkpoint/latest -> (old checkpoints removed) -> done.json

A resume takes the newest intact checkpoint. Until the new one is whole on storage that is the previous one,
and what came before it is newer but consistent with it: the rows past it are truncated, the replay file's
overwritten rows are restored from the undo log, which reaches back to it because a pushed run keeps two
checkpoints (``--keep-checkpoints`` >= 2). A file is uploaded only when its size or mtime changed since the
last push or pull (``.mirror.json`` in the local seed directory records them).
"""

from __future__ import annotations

import contextlib
import json
import os
import posixpath
import shutil
import tempfile

MANIFEST = ".mirror.json"
HEAVY = ("checkpoint/", "replay/", "tb/", "video/")  # not needed to read a run's rows (status, report)


def _rank(rel: str) -> int:
    if rel == "config.json":
        return 0
    if rel == "replay/undo.bin":
        return 1
    if rel.startswith("replay/"):
        return 2
    if rel == "checkpoint/latest":
        return 5
    if rel.startswith("checkpoint/"):
        return 4
    if rel == "done.json":
        return 7
    return 3


def upload_order(rels) -> list[str]:
    """``rels`` (paths inside a seed directory) in the order ``push`` uploads them."""
    return sorted(rels, key=lambda r: (_rank(r), r))


class Storage:
    """Where runs live: ``uri`` a local path (made absolute here, on the driver) or a ``pyarrow.fs`` URI."""

    def __init__(self, uri: str):
        try:
            from pyarrow import fs
        except ImportError:
            from coopac.errors import UserError

            raise UserError("--storage needs pyarrow: pip install 'coopac[ray]'") from None
        self._fs = fs
        if "://" in uri:
            try:
                self.fs, self.base = fs.FileSystem.from_uri(uri)
            except (ValueError, OSError) as exc:
                from coopac.errors import UserError

                raise UserError(f"--storage {uri!r}: {exc}") from None
            self.uri = uri.rstrip("/")
        else:
            self.fs, self.base = fs.LocalFileSystem(), os.path.abspath(uri)
            self.uri = self.base
        self.base = self.base.rstrip("/") or "/"
        self.atomic_put = self.fs.type_name in ("s3", "gcs")  # an object appears whole at close

    def join(self, rel: str) -> str:
        """The URI of ``rel`` below this storage (what another process opens with ``Storage``)."""
        return f"{self.uri}/{rel}" if rel else self.uri

    def _path(self, rel: str) -> str:
        return posixpath.join(self.base, rel) if rel else self.base

    def files(self, rel: str) -> dict[str, int]:
        """The files below ``rel`` as {path relative to rel: size}; {} where there is nothing."""
        root = self._path(rel)
        found = self.fs.get_file_info(self._fs.FileSelector(root, recursive=True, allow_not_found=True))
        return {
            posixpath.relpath(i.path, root): i.size
            for i in found
            if i.type == self._fs.FileType.File and ".tmp-push" not in i.path
        }

    def exists(self, rel: str) -> bool:
        return self.fs.get_file_info(self._path(rel)).type == self._fs.FileType.File

    def read_text(self, rel: str) -> str:
        with self.fs.open_input_stream(self._path(rel)) as f:
            return f.read().decode()

    def put(self, local: str, rel: str) -> None:
        """Copy the local file ``local`` to ``rel``, whole: readers see the old file or the new one."""
        final = self._path(rel)
        self.fs.create_dir(posixpath.dirname(final), recursive=True)
        target = final if self.atomic_put else f"{final}.tmp-push"
        with open(local, "rb") as src, self.fs.open_output_stream(target) as dst:
            shutil.copyfileobj(src, dst, 1 << 22)
        if target != final:
            self.fs.move(target, final)

    def get(self, rel: str, local: str) -> None:
        os.makedirs(os.path.dirname(local) or ".", exist_ok=True)
        with self.fs.open_input_stream(self._path(rel)) as src, open(local + ".tmp-pull", "wb") as dst:
            shutil.copyfileobj(src, dst, 1 << 22)
        os.replace(local + ".tmp-pull", local)

    def delete(self, rel: str) -> None:
        self.fs.delete_file(self._path(rel))

    def delete_dir(self, rel: str) -> None:
        if self.fs.get_file_info(self._path(rel)).type == self._fs.FileType.Directory:
            self.fs.delete_dir(self._path(rel))


def _local_files(seed_dir: str) -> dict[str, tuple[int, int]]:
    """{path relative to seed_dir: (size, mtime_ns)} of the files a push copies (no temporaries)."""
    out = {}
    for root, dirs, names in os.walk(seed_dir):
        dirs[:] = [d for d in dirs if not d.startswith(".tmp-")]
        for name in names:
            if name == MANIFEST or name.startswith(".") or name.endswith(".tmp-pull"):
                continue
            path = os.path.join(root, name)
            st = os.stat(path)
            out[os.path.relpath(path, seed_dir).replace(os.sep, "/")] = (st.st_size, st.st_mtime_ns)
    return out


def _read_manifest(seed_dir: str) -> dict:
    try:
        with open(os.path.join(seed_dir, MANIFEST)) as f:
            return {k: tuple(v) for k, v in json.load(f).items()}
    except (OSError, ValueError, TypeError, AttributeError, RecursionError):  # damaged: push everything again
        return {}


def _write_manifest(seed_dir: str, files: dict) -> None:
    tmp = os.path.join(seed_dir, MANIFEST + ".tmp")
    with open(tmp, "w") as f:
        json.dump(files, f, sort_keys=True)
    os.replace(tmp, os.path.join(seed_dir, MANIFEST))


def push(storage: Storage, seed_dir: str, rel: str) -> int:
    """Copy ``seed_dir`` to ``rel`` on storage in the resumable order (module docstring), only what changed
    since the last push or pull; files storage has and the seed directory no longer has (old checkpoints,
    a ``done.json`` an extension removed) go after ``latest``. Returns the number of files uploaded."""
    local = _local_files(seed_dir)
    sent = _read_manifest(seed_dir)
    remote = storage.files(rel)
    changed = [r for r in upload_order(local) if sent.get(r) != local[r] or r not in remote]
    stale = sorted(set(remote) - set(local))
    for r in (x for x in changed if _rank(x) < 7):
        storage.put(os.path.join(seed_dir, r), posixpath.join(rel, r))
    for r in stale:
        storage.delete(posixpath.join(rel, r))
    for d in sorted({posixpath.dirname(r) for r in stale} - {""}):  # a removed checkpoint's directory
        if not os.path.isdir(os.path.join(seed_dir, d)):
            storage.delete_dir(posixpath.join(rel, d))
    if "done.json" in changed:
        storage.put(os.path.join(seed_dir, "done.json"), posixpath.join(rel, "done.json"))
    _write_manifest(seed_dir, local)
    return len(changed)


def pull(storage: Storage, rel: str, seed_dir: str) -> bool:
    """Replace ``seed_dir`` by storage's copy of ``rel`` (nothing there: ``seed_dir`` is removed). Returns
    whether storage had it."""
    remote = storage.files(rel)
    if os.path.isdir(seed_dir):
        shutil.rmtree(seed_dir)
    if not remote:
        return False
    staging = seed_dir.rstrip(os.sep) + ".tmp-pull"
    shutil.rmtree(staging, ignore_errors=True)
    for r in remote:
        storage.get(posixpath.join(rel, r), os.path.join(staging, *r.split("/")))
    os.replace(staging, seed_dir)
    _write_manifest(seed_dir, _local_files(seed_dir))
    return True


def fetch_rows(storage: Storage, local_root: str) -> int:
    """Every run's files but checkpoints, replay, events and videos (config, metrics, timing, segments,
    done.json: what ``status``, ``collect`` and ``report`` read) into ``local_root``, in storage's layout.
    Returns the number of files fetched."""
    count = 0
    for r in storage.files(""):
        parts = r.split("/")
        if any(f"{p}/" in HEAVY for p in parts[:-1]) or parts[0] == ".sweep":
            continue
        storage.get(r, os.path.join(local_root, *parts))
        count += 1
    return count


class RunMirror:
    """A trainer's seed directories pushed to ``uri`` (the run root on storage: it holds ``seed<k>/``)."""

    def __init__(self, uri: str):
        self.storage = Storage(uri)

    def push(self, dirs: list[str]) -> None:
        for d in dirs:
            push(self.storage, d, os.path.basename(os.path.normpath(d)))


@contextlib.contextmanager
def rows_view(uri: str):
    """A temporary local directory holding storage ``uri``'s rows (``fetch_rows``), removed afterwards:
    what ``status``, ``collect`` and ``report`` read when given ``--storage``. Yields (Storage, directory)."""
    storage = Storage(uri)
    local = tempfile.mkdtemp(prefix="coopac-storage-")
    try:
        fetch_rows(storage, local)
        yield storage, local
    finally:
        shutil.rmtree(local, ignore_errors=True)

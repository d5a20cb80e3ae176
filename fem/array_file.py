"""Checksummed raw ``.npy`` files that many processes can memory-map (one copy per node).

A large cached array (the modal shapes) is written once as a plain ``.npy`` file and opened
with ``numpy.load(mmap_mode="r")``: the ranks of a node then share the operating system's page
cache instead of holding a private copy each, and pages a process never reads are never read
from disk.

Corruption checks. The writer hashes the data as it writes it: a sha256 of the whole file and
one sha256 per block of ``block_bytes``. The reader always checks the ``.npy`` header (shape,
dtype, order) and the exact file size (truncation). Then:

- ``verify="full"`` hashes the whole file against the full sha256;
- ``verify="auto"`` (default) does that full check once per file *version* (its inode, size
  and modification time, recorded in a ``.verified`` stamp beside it) and otherwise checks a
  random sample of ``n_sample`` blocks (plus the first and the last) against their digests.
  A file that was rewritten, truncated, extended or copied over has a new version and is fully
  verified again; corruption that changes neither size nor modification time (bit rot under
  the file system) is found only when a sampled block hits it, and every load samples anew;
- ``verify="header"``: header and size only.

Files up to ``(n_sample + 2) * block_bytes`` are hashed completely on every load.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "ArrayDigest",
    "arrays_sha256",
    "load_checked_npz",
    "open_checked_npy",
    "replace_atomically",
    "save_checked_npz",
    "write_checked_npy",
]

BLOCK_BYTES = 4 << 20  # bytes per digest block
N_SAMPLE = 6  # random blocks checked per load, besides the first and the last


@dataclass(frozen=True)
class ArrayDigest:
    """What the writer recorded about a ``.npy`` file (store it with the metadata).

    Attributes
    ----------
    shape, dtype : the array's shape and numpy dtype string (``"<f8"``).
    file_bytes : size of the whole file, header included.
    sha256 : hex digest of the whole file.
    block_bytes : bytes per block of ``block_sha256``.
    block_sha256 : hex digest of each block of the file (the last one may be short).
    """

    shape: tuple[int, ...]
    dtype: str
    file_bytes: int
    sha256: str
    block_bytes: int
    block_sha256: tuple[str, ...]

    def to_json(self) -> str:
        d = self.__dict__.copy()
        d["shape"], d["block_sha256"] = list(self.shape), list(self.block_sha256)
        return json.dumps(d, sort_keys=True)

    @staticmethod
    def from_json(text: str) -> ArrayDigest:
        d = json.loads(text)
        return ArrayDigest(
            tuple(int(s) for s in d["shape"]), str(d["dtype"]), int(d["file_bytes"]),
            str(d["sha256"]), int(d["block_bytes"]), tuple(d["block_sha256"]),
        )  # fmt: skip


def _stamp_path(path: Path) -> Path:
    return path.with_name(path.name + ".verified")


def _version(path: Path) -> dict:
    st = os.stat(path)
    return {"ino": st.st_ino, "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _write_stamp(path: Path, digest: ArrayDigest) -> None:
    """Record that this version of ``path`` was hashed completely (best effort, atomic)."""
    stamp = {**_version(path), "sha256": digest.sha256}
    try:
        replace_atomically(_stamp_path(path), lambda tmp: Path(tmp).write_text(json.dumps(stamp)))
    except OSError:  # a read-only cache still works, it is only verified in full each time
        pass


def _stamp_valid(path: Path, digest: ArrayDigest) -> bool:
    try:
        stamp = json.loads(_stamp_path(path).read_text())
    except (OSError, ValueError):
        return False
    return stamp == {**_version(path), "sha256": digest.sha256}


def write_checked_npy(
    path: str | os.PathLike, array: np.ndarray, *, block_bytes: int = BLOCK_BYTES
) -> ArrayDigest:
    """Write ``array`` as a C-ordered ``.npy`` file atomically and return its digests.

    One process (rank 0) writes. The data are hashed from the bytes written, block by block.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    a = np.asarray(array)
    if not a.flags.c_contiguous:
        a = np.ascontiguousarray(a)
    digests: list[ArrayDigest] = []

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            np.lib.format.write_array_header_1_0(
                f, {"descr": a.dtype.str, "fortran_order": False, "shape": a.shape}
            )
            f.write(memoryview(a.reshape(-1)).cast("B"))
        digests.append(_digest_file(Path(tmp), a.shape, a.dtype.str, block_bytes))

    replace_atomically(path, write)
    _write_stamp(path, digests[0])
    return digests[0]


def _digest_file(path: Path, shape, dtype: str, block_bytes: int) -> ArrayDigest:
    full = hashlib.sha256()
    blocks = []
    with open(path, "rb") as f:
        while chunk := f.read(block_bytes):
            full.update(chunk)
            blocks.append(hashlib.sha256(chunk).hexdigest())
    size = os.path.getsize(path)
    return ArrayDigest(tuple(shape), dtype, size, full.hexdigest(), block_bytes, tuple(blocks))


def open_checked_npy(
    path: str | os.PathLike,
    digest: ArrayDigest,
    *,
    verify: str = "auto",
    n_sample: int = N_SAMPLE,
) -> np.ndarray:
    """Memory-map a file written by :func:`write_checked_npy`, read-only, after checking it.

    Raises ValueError (naming the file and what failed) if the header, the size or a checked
    digest does not match ``digest``. ``verify``: ``"auto"``, ``"full"`` or ``"header"``
    (module docstring).
    """
    path = Path(path)
    if verify not in ("auto", "full", "header"):
        raise ValueError(f"verify: must be auto, full or header, got {verify!r}")
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            major, _minor = np.lib.format.read_magic(f)
            if major != 1:
                raise ValueError(f"npy version {major}")
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable array file ({exc})") from exc
    if tuple(shape) != digest.shape or dtype.str != digest.dtype or fortran:
        raise ValueError(
            f"{path}: header {shape} {dtype.str} fortran={fortran}, expected "
            f"{digest.shape} {digest.dtype} (stale or damaged)"
        )
    if size != digest.file_bytes:
        raise ValueError(f"{path}: {size} bytes, expected {digest.file_bytes} (truncated?)")
    n_blocks = len(digest.block_sha256)
    if verify == "full" or (verify == "auto" and not _stamp_valid(path, digest)):
        got = _digest_file(path, shape, dtype.str, digest.block_bytes)
        if got.sha256 != digest.sha256:
            pairs = zip(got.block_sha256, digest.block_sha256, strict=True)
            bad = [i for i, (a, b) in enumerate(pairs) if a != b]
            raise ValueError(f"{path}: checksum mismatch in blocks {bad[:5]} (corrupt)")
        _write_stamp(path, digest)
    elif verify == "auto":
        rng = np.random.default_rng()
        picks = {0, n_blocks - 1}
        if n_blocks > 2:
            picks |= set(rng.choice(np.arange(1, n_blocks - 1), size=min(n_sample, n_blocks - 2),
                                    replace=False).tolist())  # fmt: skip
        with open(path, "rb") as f:
            for i in sorted(picks):
                f.seek(i * digest.block_bytes)
                chunk = f.read(digest.block_bytes)
                if hashlib.sha256(chunk).hexdigest() != digest.block_sha256[i]:
                    raise ValueError(f"{path}: checksum mismatch in block {i} (corrupt)")
    return np.load(path, mmap_mode="r")


def arrays_sha256(arrays: dict[str, np.ndarray]) -> str:
    """sha256 of named arrays (names, dtypes, shapes and bytes, in name order)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def replace_atomically(path: str | os.PathLike, write: Callable[[str], None]) -> Path:
    """Run ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``: a
    reader sees the old file or the complete new one, never half of it. The temporary file is
    removed if ``write`` fails. One process."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def save_checked_npz(
    path: str | os.PathLike,
    fmt: str,
    key: str,
    arrays: dict[str, np.ndarray],
    extra: tuple[str, ...] = (),
) -> Path:
    """Write ``arrays`` to the ``.npz`` file ``path`` atomically, with the strings ``fmt`` (file
    format), ``key`` (what the arrays were computed from), ``extra`` and the arrays' sha256
    (see :func:`load_checked_npz`). One process."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = np.array([fmt, key, *extra, arrays_sha256(arrays)])

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, meta=meta, **arrays)

    return replace_atomically(path, write)


def load_checked_npz(
    path: str | os.PathLike, what: str, fmt: str, key: str
) -> tuple[list[str], dict[str, np.ndarray]]:
    """The ``extra`` strings and the arrays of a file of :func:`save_checked_npz`.

    ValueError naming the file if it is absent or unreadable (``what``: e.g. ``"design"``), of
    another format, of another key (stale), or its arrays do not match their sha256
    (truncated, corrupt).
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = [str(v) for v in z["meta"]]
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: not a readable {what} file ({exc})") from exc
    if len(meta) < 3 or meta[0] != fmt:
        raise ValueError(f"{path}: format {meta[:1]}, expected {fmt!r}")
    if meta[1] != key:
        raise ValueError(f"{path}: stale (key {meta[1][:16]}..., expected {key[:16]}...)")
    if meta[-1] != arrays_sha256(arrays):
        raise ValueError(f"{path}: checksum mismatch (corrupt)")
    return meta[2:-1], arrays

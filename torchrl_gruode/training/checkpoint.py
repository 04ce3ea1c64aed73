"""Atomic checkpoints that load without running code: a killed run never leaves a broken one.

Each checkpoint is a folder ``<root>/step_<frames>/`` holding ``state.pt``
(networks, optimizers, entropy coefficient, target networks, counters, random
states, the config and the history as plain containers) and ``buffer/`` (the
filled part of the replay buffer's storage and its writer's cursor in
``buffer.pt``, described by ``meta.json``). Every file is read with
``torch.load(weights_only=True)``: a file that would need to unpickle an
object (a crafted payload) is refused, never run. TorchRL's own buffer dump
(``ReplayBuffer.dumps``) is not used because it writes and reads a pickle
(``prefetch.pkl``) and the whole capacity of the storage.

The write protocol: the folder is written under a temporary name, each file is
fsynced, then the folder, then it is renamed into place and the parent is
fsynced; only then does ``<root>/latest`` (itself written, fsynced and replaced
with ``os.replace``) point at it. A checkpoint is never written over: re-saving
a name that exists writes ``<name>.1`` (``.2``, ...) and moves the pointer
there, so the folder ``latest`` names is never deleted before the pointer
moved. Older folders are removed last, so at any instant the pointer names a
complete checkpoint. :func:`load_checkpoint` falls back to the previous
checkpoint (with a warning) when the latest one cannot be read.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

__all__ = [
    "CheckpointError",
    "safe_load",
    "save_checkpoint",
    "load_checkpoint",
    "latest_checkpoint",
    "list_checkpoints",
    "save_buffer",
    "load_buffer",
    "rng_state",
    "set_rng_state",
]

LATEST = "latest"
BUFFER_FORMAT = 1
#: numpy arrays of plain dtypes, which checkpoints written before the JSON-safe RNG state hold
_NUMPY_ARRAYS = [
    getattr(np, "_core", None) and np._core.multiarray._reconstruct or np.core.multiarray._reconstruct,
    np.ndarray,
    np.dtype,
    type(np.dtype(np.uint32)),
]


class CheckpointError(RuntimeError):
    """A checkpoint (or replay-buffer dump) that is missing, truncated, corrupt or refused.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "state.pt"
        >>> _ = path.write_bytes(b"")
        >>> try:
        ...     safe_load(path)
        ... except CheckpointError as err:
        ...     print(str(err).replace(str(path), "<path>"), isinstance(err, RuntimeError))
        file <path> is empty (0 bytes) True
    """


def rng_state() -> dict[str, Any]:
    """The random states of torch, numpy and ``random``, as tensors, numbers and lists.

    Plain types only, so that ``torch.load(weights_only=True)`` reads them back.

    Examples:
        >>> state = rng_state()
        >>> sorted(state), type(state["numpy"]["keys"]).__name__
        (['numpy', 'python', 'torch'], 'Tensor')
    """
    name, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "name": str(name),
            "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "python": [int(version), [int(x) for x in internal], gauss],
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned.

    Examples:
        >>> import numpy as np, random, torch
        >>> s = rng_state(); a = (torch.rand(1), np.random.rand(), random.random())
        >>> set_rng_state(s)
        >>> (torch.rand(1), np.random.rand(), random.random()) == a
        True
    """
    torch.set_rng_state(state["torch"])
    npy = state["numpy"]
    if isinstance(npy, dict):
        keys = npy["keys"].numpy().astype(np.uint32)
        npy = (npy["name"], keys, npy["pos"], npy["has_gauss"], npy["cached_gaussian"])
    np.random.set_state(npy)  # (a tuple in checkpoints written before the dict)
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _save_file(obj: Any, path: Path) -> None:
    """``torch.save`` then fsync."""
    with open(path, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())


def safe_load(path: str | Path, what: str = "file") -> Any:
    """``torch.load(path, weights_only=True)``; every failure a :class:`CheckpointError` naming ``path``.

    Examples:
        >>> import pickle, tempfile
        >>> path = Path(tempfile.mkdtemp()) / "x.pt"
        >>> _ = path.write_bytes(pickle.dumps(print))  # a callable: refused
        >>> safe_load(path)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        torchrl_gruode.training.checkpoint.CheckpointError: cannot read file ...
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{what} {path} is missing")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{what} {path} is empty (0 bytes)")
    try:
        with torch.serialization.safe_globals(_NUMPY_ARRAYS):  # plain arrays (older checkpoints)
            return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as err:  # noqa: BLE001 - truncated zip, garbage, refused pickle, ...
        text = str(err)
        lines = [ln.strip() for ln in text.splitlines() if ln.strip().startswith("Unsupported")]
        if "Weights only load failed" in text:
            detail = f"weights_only=True refused it: {lines[0] if lines else 'not plain tensors'}"
        else:
            detail = f"{type(err).__name__}: {text.strip().splitlines()[0][:200] if text.strip() else ''}"
        raise CheckpointError(
            f"cannot read {what} {path}: it is truncated, corrupt or not a plain-tensor checkpoint "
            f"(nothing in it was run; {detail})"
        ) from err


def _flat_key(key) -> str:
    return "/".join(key) if isinstance(key, tuple) else key


def save_buffer(buffer, path: str | Path) -> Path:
    """Write the filled part of ``buffer``'s storage and its writer's state under ``path``.

    ``buffer.pt`` holds ``{"storage": {key: tensor}, "writer": state}`` (nested
    keys joined with ``/``); ``meta.json`` holds the length, the capacity, the
    keys' shapes and dtypes and the byte size of ``buffer.pt``, checked on load.

    Examples:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = rb.extend(TensorDict({"x": torch.arange(10.0)}, [10]))
        >>> path = save_buffer(rb, tempfile.mkdtemp())
        >>> json.loads((path / "meta.json").read_text())["len"]
        10
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    storage = buffer.storage
    n = len(storage)
    meta: dict[str, Any] = {"format": BUFFER_FORMAT, "len": n, "capacity": int(storage.max_size)}
    if n:
        data = storage.get(slice(0, n))
        # clone: a slice is a view, and torch.save would write the whole storage under it
        tensors = {_flat_key(k): v.clone() for k, v in data.items(True, True)}
        _save_file({"storage": tensors, "writer": buffer.writer.state_dict()}, path / "buffer.pt")
        meta["keys"] = {k: {"shape": list(v.shape), "dtype": str(v.dtype)} for k, v in tensors.items()}
        meta["batch_size"] = list(data.batch_size)  # [n], or [n, steps] for a buffer of whole trials
        meta["bytes"] = (path / "buffer.pt").stat().st_size
    with open(path / "meta.json", "w") as f:
        json.dump(meta, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    _fsync_dir(path)
    return path


def load_buffer(buffer, path: str | Path) -> int:
    """Fill the empty ``buffer`` from :func:`save_buffer`'s folder; returns the number of items.

    Everything is read and checked before the buffer is touched, so a failure
    leaves it empty.

    Raises:
        CheckpointError: a missing, short or inconsistent file, or a buffer too small.

    Examples:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = rb.extend(TensorDict({"x": torch.arange(10.0)}, [10]))
        >>> path = save_buffer(rb, tempfile.mkdtemp())
        >>> new = ReplayBuffer(storage=LazyTensorStorage(100))
        >>> load_buffer(new, path), torch.equal(new.storage.get(slice(0, 10))["x"], torch.arange(10.0))
        (10, True)
    """
    path = Path(path)
    meta_path = path / "meta.json"
    if not meta_path.is_file() and (path / "storage").is_dir():
        raise CheckpointError(
            f"replay buffer {path} is TorchRL's dump (a checkpoint from before the pickle-free "
            "format); it is not read, since loading it would unpickle prefetch.pkl"
        )
    if not meta_path.is_file():
        raise CheckpointError(f"replay buffer {path} is missing (no meta.json): cannot resume without it")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as err:
        raise CheckpointError(f"cannot read {meta_path}: {err}") from err
    if meta.get("format") != BUFFER_FORMAT:
        raise CheckpointError(f"{meta_path}: unknown buffer format {meta.get('format')!r}")
    n = int(meta["len"])
    if n > buffer.storage.max_size:
        raise CheckpointError(
            f"the saved replay buffer holds {n} items, more than this buffer's capacity "
            f"{buffer.storage.max_size} (buffer.size changed?)"
        )
    if len(buffer.storage):
        raise CheckpointError(f"load_buffer fills an empty buffer; this one holds {len(buffer.storage)}")
    if n == 0:
        return 0
    file = path / "buffer.pt"
    if not file.is_file():
        raise CheckpointError(f"replay buffer file {file} is missing")
    size = file.stat().st_size
    if size != meta["bytes"]:
        raise CheckpointError(f"replay buffer file {file} is short or altered: {size} bytes, expected {meta['bytes']}")
    saved = safe_load(file, "replay buffer file")
    tensors = saved.get("storage") if isinstance(saved, dict) else None
    if not isinstance(tensors, dict) or set(tensors) != set(meta["keys"]):
        raise CheckpointError(f"replay buffer file {file} does not hold the keys meta.json lists")
    for key, info in meta["keys"].items():
        value = tensors[key]
        if list(value.shape) != info["shape"] or str(value.dtype) != info["dtype"] or value.shape[0] != n:
            raise CheckpointError(f"replay buffer entry {key!r} in {file} has shape {list(value.shape)} "
                                  f"and dtype {value.dtype}, expected {info}")  # fmt: skip
    batch_size = meta.get("batch_size", [n])  # older dumps: one batch dimension
    if not (isinstance(batch_size, list) and batch_size[:1] == [n]):
        raise CheckpointError(f"{meta_path}: batch_size {batch_size!r} does not start with its {n} items")
    try:
        data = TensorDict({tuple(k.split("/")): v for k, v in tensors.items()}, batch_size=batch_size)
    except RuntimeError as err:
        raise CheckpointError(f"replay buffer file {file} does not match batch_size {batch_size}: {err}") from err
    buffer.storage.set(torch.arange(n), data)
    buffer.writer.load_state_dict(saved["writer"])
    return n


def list_checkpoints(root: str | Path) -> list[Path]:
    """The checkpoint folders under ``root``, oldest first (temporary folders excluded).

    Examples:
        >>> import tempfile
        >>> list_checkpoints(tempfile.mkdtemp())
        []
    """
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))


def _free_name(root: Path, name: str) -> str:
    if not (root / name).exists():
        return name
    k = 1
    while (root / f"{name}.{k}").exists():
        k += 1
    return f"{name}.{k}"


def save_checkpoint(root: str | Path, name: str, state: dict[str, Any], buffer=None, *, keep: int = 1) -> Path:
    """Write ``state`` (and ``buffer``) as checkpoint ``name`` under ``root``, atomically.

    Args:
        root: the checkpoints folder.
        name: the checkpoint's folder name (e.g. ``"step_000010000"``); when a
            folder of that name exists, ``<name>.1`` (``.2``, ...) is written
            instead, so that no checkpoint is deleted before the pointer moved.
        state: what ``torch.save`` takes and ``torch.load(weights_only=True)``
            reads back: tensors, state dicts, numbers, strings, lists and dicts.
        buffer: a TorchRL replay buffer, saved with :func:`save_buffer` (optional).

    Keyword Args:
        keep: how many checkpoints to keep (the newest ones).

    Returns:
        The checkpoint's folder.

    Examples:
        >>> import tempfile
        >>> root = tempfile.mkdtemp()
        >>> path = save_checkpoint(root, "step_1", {"frames": 1})
        >>> save_checkpoint(root, "step_1", {"frames": 1}).name
        'step_1.1'
        >>> load_checkpoint(root)[0]["frames"], [p.name for p in list_checkpoints(root)]
        (1, ['step_1.1'])
    """
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got keep={keep}")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for stale in root.glob(".*.tmp"):  # left by a killed run
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
    name = _free_name(root, name)
    final = root / name
    tmp = root / f".{name}.tmp"
    tmp.mkdir()
    _save_file(state, tmp / "state.pt")
    if buffer is not None:
        save_buffer(buffer, tmp / "buffer")
    _fsync_dir(tmp)
    os.replace(tmp, final)
    _fsync_dir(root)
    pointer_tmp = root / f".{LATEST}.tmp"
    with open(pointer_tmp, "w") as f:
        f.write(name)
        f.flush()
        os.fsync(f.fileno())
    os.replace(pointer_tmp, root / LATEST)
    _fsync_dir(root)
    ckpts = list_checkpoints(root)
    for old in ckpts[: max(len(ckpts) - keep, 0)]:
        if old.name != name:
            shutil.rmtree(old, ignore_errors=True)
    return final


def latest_checkpoint(root: str | Path) -> Path | None:
    """The folder the ``latest`` pointer names, or None when there is no pointer.

    Examples:
        >>> import tempfile
        >>> latest_checkpoint(tempfile.mkdtemp()) is None
        True
    """
    pointer = Path(root) / LATEST
    if not pointer.is_file():
        return None
    return Path(root) / pointer.read_text().strip()


def _load_one(path: Path, buffer) -> dict[str, Any]:
    state = safe_load(path / "state.pt", "checkpoint file")
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint file {path / 'state.pt'} holds a {type(state).__name__}, not a dict")
    if buffer is not None:
        load_buffer(buffer, path / "buffer")
    return state


def load_checkpoint(root: str | Path, buffer=None) -> tuple[dict[str, Any], Path]:
    """Load the latest readable checkpoint under ``root`` (and fill the empty ``buffer`` from it).

    When the checkpoint ``latest`` names cannot be read (missing, truncated,
    garbage, a refused payload, a missing or short buffer file), the older kept
    ones are tried, newest first, with a warning for each that failed.

    Raises:
        FileNotFoundError: when ``root`` holds no checkpoint.
        CheckpointError: when no kept checkpoint can be read (each failure listed).

    Examples:
        >>> import tempfile
        >>> load_checkpoint(tempfile.mkdtemp())  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        FileNotFoundError: no checkpoint under ...
    """
    root = Path(root)
    latest = latest_checkpoint(root)
    ckpts = list_checkpoints(root)
    if latest is None and not ckpts:
        raise FileNotFoundError(f"no checkpoint under {root} (expected a '{LATEST}' pointer file)")
    candidates = ([latest] if latest is not None else []) + [p for p in reversed(ckpts) if p != latest]
    failures = []
    for path in candidates:
        try:
            state = _load_one(path, buffer)
        except CheckpointError as err:
            failures.append(f"{path.name}: {err}")
            continue
        for failure in failures:
            warnings.warn(f"skipped an unreadable checkpoint, loaded {path} instead: {failure}", stacklevel=2)
        return state, path
    raise CheckpointError(f"no readable checkpoint under {root}:\n  " + "\n  ".join(failures))

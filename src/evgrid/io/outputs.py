"""Output folders: the contract between evgrid and the user's disk.

Every command that writes results (``evgrid demo``, ``evgrid run``, and ``evgrid batch`` once per
recording) goes through :class:`OutputFolder`, which keeps these promises:

1. **Only named outputs.** A run declares its outputs up front (``run.json``, ``frames``, ...);
   it writes those into the folder, plus its manifest ``.evgrid-manifest.json`` and, while it is
   under way, one hidden staging folder ``.evgrid-staging-<pid>-<id>``. Nothing else.
2. **Never another's file.** The manifest lists every file evgrid wrote (with its size and
   modification time). Only those, unchanged, are ever replaced or removed. A file the user
   wrote, or one of evgrid's that the user changed since, is never touched.
3. **A folder holding other files is refused** with a one-line :class:`~evgrid.errors.OutputError`
   saying how to go on: another folder, or ``force=True`` (``--force``) to write beside those
   files. Even then a name clash with a file evgrid did not write is refused.
4. **All at once.** Outputs are written into the staging folder; at the end, under a lock, the
   previous run's outputs are moved into the staging folder, the new ones moved out of it, and the
   new manifest moved into place last: the commit point. A failure before it moves everything back;
   a run killed in that short window is rolled back by the next run into the same folder. The
   staging folder lives *inside* the output folder, so every move is a rename on one file system
   (``--out /mnt/usb``, ``--out .`` and ``--out ../x`` from inside ``x`` all work).
5. **Leftovers are cleared.** A killed run's staging folder is recognisable by its name and by
   the lock its run no longer holds; the next run into the same folder removes it. Older evgrid
   versions (before the manifest) staged beside the folder, in ``.<name>.tmp-<8 characters>``;
   the next run removes such a folder only when everything in it is provably theirs
   (:func:`old_staging_leftovers`): plain files and folders of the current user, each named as
   those versions named their outputs and temporaries, the pictures with PNG / GIF content, the
   CSVs with evgrid's header. Anything else keeps the whole folder; its files are removed one by
   one, so a file that appears meanwhile stays (and so does its folder).

Examples
--------
>>> import tempfile, pathlib
>>> out = pathlib.Path(tempfile.mkdtemp()) / "results"
>>> with OutputFolder(out, ["numbers.txt"]) as staged:
...     _ = staged.path("numbers.txt").write_text("1 2 3")
>>> sorted(p.name for p in out.iterdir())
['.evgrid-manifest.json', 'numbers.txt']
>>> _ = (out / "notes.txt").write_text("mine")
>>> OutputFolder(out, ["numbers.txt"]).open()
Traceback (most recent call last):
...
evgrid.errors.OutputError: ...
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import signal
import threading
import uuid
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evgrid.errors import OutputError
from evgrid.io.files import atomic_write, current_umask

try:  # POSIX: advisory locks tell a live run from a killed one
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "MANIFEST",
    "STAGING_PREFIX",
    "OutputFolder",
    "OwnedOutputs",
    "inspect_folder",
    "old_staging_leftovers",
]

#: The manifest of evgrid's own outputs in a folder (written last, the commit point).
MANIFEST = ".evgrid-manifest.json"
#: Name prefix of the staging folder of a run under way (or of a killed run's leftover).
STAGING_PREFIX = ".evgrid-staging-"
_REPLACED = ".replaced"  # inside a staging folder: the previous outputs, during the swap
_MANIFEST_KIND = "evgrid output manifest"
_SIGNALS = tuple(
    s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None
)


@dataclass(frozen=True)
class OwnedOutputs:
    """What a folder holds, as seen against its manifest.

    Attributes
    ----------
    owned : tuple of str
        Top-level entries evgrid wrote and nobody changed since: it may replace them.
    foreign : tuple of str
        Top-level entries evgrid did not write, or changed after it wrote them: never touched.
    changed : tuple of str
        The subset of ``foreign`` that the manifest lists but whose content changed.
    staging : tuple of str
        Staging folders of runs (live or killed).
    """

    owned: tuple[str, ...]
    foreign: tuple[str, ...]
    changed: tuple[str, ...]
    staging: tuple[str, ...]


# ---------------------------------------------------------------------------------------------
# the manifest
# ---------------------------------------------------------------------------------------------


def _stat_key(path: Path) -> list[int]:
    st = path.lstat()
    return [int(st.st_size), int(st.st_mtime_ns)]


def _walk(root: Path, name: str) -> tuple[dict[str, list[int]], list[str], bool]:
    """Files (relative path -> [size, mtime_ns]) and folders under ``root / name``.

    The third value is False where something is neither a plain file nor a folder (a link, a
    socket): evgrid never writes those, so their presence makes the entry foreign.
    """
    files: dict[str, list[int]] = {}
    folders: list[str] = []
    top = root / name
    if top.is_symlink() or not (top.is_file() or top.is_dir()):
        return files, folders, False
    if top.is_file():
        files[name] = _stat_key(top)
        return files, folders, True
    folders.append(name)
    plain = True
    for dirpath, dirnames, filenames in os.walk(top):
        base = Path(dirpath)
        for d in dirnames:
            p = base / d
            if p.is_symlink():
                plain = False
            folders.append(p.relative_to(root).as_posix())
        for f in filenames:
            p = base / f
            if p.is_symlink() or not p.is_file():
                plain = False
                continue
            files[p.relative_to(root).as_posix()] = _stat_key(p)
    return files, folders, plain


def _read_manifest(folder: Path) -> dict | None:
    """The folder's manifest, or None without one; a manifest evgrid cannot read is foreign."""
    path = folder / MANIFEST
    if not path.exists() and not path.is_symlink():
        return None
    try:
        if path.is_symlink() or not path.is_file():
            raise ValueError("not a plain file")
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or data.get("kind") != _MANIFEST_KIND:
            raise ValueError("not evgrid's manifest")
        if not (isinstance(data.get("outputs"), list) and isinstance(data.get("files"), dict)
                and isinstance(data.get("folders"), list)):
            raise ValueError("incomplete")
    except (OSError, ValueError) as err:
        raise OutputError(
            f"{path} is not a manifest evgrid can read ({err}); evgrid never overwrites a file "
            "it did not write: move it away or choose another folder"
        ) from None
    return data


def _manifest_for(folder: Path, names: Sequence[str], command: str) -> dict:
    from evgrid import __version__

    files: dict[str, list[int]] = {}
    folders: list[str] = []
    for name in names:
        f, d, _ = _walk(folder, name)
        files.update(f)
        folders.extend(d)
    return {
        "kind": _MANIFEST_KIND,
        "evgrid": __version__,
        "command": command,
        "outputs": list(names),
        "files": files,
        "folders": folders,
    }


def _is_staging(name: str) -> bool:
    return name.startswith(STAGING_PREFIX)


def inspect_folder(folder: str | os.PathLike[str]) -> OwnedOutputs:
    """Sort a folder's entries into evgrid's own outputs, foreign entries and staging folders.

    Parameters
    ----------
    folder : path-like
        An existing folder.

    Returns
    -------
    OwnedOutputs

    Raises
    ------
    OutputError
        The folder holds a ``.evgrid-manifest.json`` that is not evgrid's.
    """
    folder = Path(folder)
    manifest = _read_manifest(folder)
    listed = set(manifest["outputs"]) if manifest else set()
    files = manifest["files"] if manifest else {}
    known_folders = set(manifest["folders"]) if manifest else set()
    owned, foreign, changed, staging = [], [], [], []
    for entry in sorted(os.listdir(folder)):
        if entry == MANIFEST:
            continue
        if _is_staging(entry) and (folder / entry).is_dir() and not (folder / entry).is_symlink():
            staging.append(entry)
            continue
        if entry not in listed:
            foreign.append(entry)
            continue
        now_files, now_folders, plain = _walk(folder, entry)
        unchanged = plain and all(files.get(k) == v for k, v in now_files.items()) and set(
            now_folders
        ) <= known_folders
        if unchanged:
            owned.append(entry)
        else:
            foreign.append(entry)
            changed.append(entry)
    return OwnedOutputs(tuple(owned), tuple(foreign), tuple(changed), tuple(staging))


# ---------------------------------------------------------------------------------------------
# locks and signals
# ---------------------------------------------------------------------------------------------


def _open_dir(path: Path) -> int:
    return os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))


def _try_lock(fd: int, *, wait: bool) -> bool:
    if fcntl is None:  # pragma: no cover - not POSIX: no way to tell live from killed runs
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
    except BlockingIOError:
        return False
    return True


@contextlib.contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """Hold the folder's lock: one run at a time cleans up, checks or swaps outputs in it."""
    fd = _open_dir(folder)
    try:
        _try_lock(fd, wait=True)
        yield
    finally:
        os.close(fd)  # closing releases the lock


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP during the swap; they are delivered right after it.

    A signal is sent to the process: the kernel hands it to any thread that does not block it,
    and CPython runs its Python handler in the main thread. A mask is per thread, so blocking
    the signals in the swapping thread alone holds nothing once another thread is alive (the
    kernels' pool, :mod:`evgrid._fastpath`; a dask worker's): that thread takes the signal, and
    the default action ends the process, or the handler raises in the main thread mid-swap.

    - The calling thread blocks them (``pthread_sigmask``, POSIX), so none lands on it.
    - In the main thread, each one that is not ignored, with a Python handler or the default
      action, is noted by a handler of ours for the length of the swap, whichever thread took
      it, and raised again (:func:`signal.raise_signal`) once the previous handler is back. A
      handler set outside Python (:func:`signal.getsignal` gives None) cannot be put back, so
      it is left: that signal is only blocked.
    - In any other thread, handlers cannot be set (:func:`signal.signal` raises ValueError);
      none is tried. ``evgrid batch`` commits each recording on a dask worker's thread. The
      signal is then the main thread's, whose handler runs there, not in the swap, which goes
      on to its end unless the process ends first (a signal's default action, a daemon thread
      at exit): then the next run into the folder rolls the swap back (contract, 4).
    """
    caught: list[int] = []
    saved: dict[int, Any] = {}  # signal.getsignal's: a callable, SIG_DFL
    if threading.current_thread() is threading.main_thread():
        for signum in _SIGNALS:
            handler = signal.getsignal(signum)
            if handler is None or handler is signal.SIG_IGN:
                continue
            saved[signum] = handler
            signal.signal(signum, lambda number, frame: caught.append(number))
    blocking = hasattr(signal, "pthread_sigmask")
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS) if blocking else None
    try:
        yield
    finally:
        for signum, handler in saved.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(caught):
            signal.raise_signal(signum)  # held by the mask, as one that came to this thread
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # all of them arrive now


# ---------------------------------------------------------------------------------------------
# the swap, its undo, and recovery of killed runs
# ---------------------------------------------------------------------------------------------


def _swap(folder: Path, staging: Path, new: Sequence[str], old: Sequence[str]) -> None:
    """Replace the ``old`` outputs of ``folder`` by the ``new`` ones of ``staging``.

    The old manifest goes first, the new one last: at every instant the folder's manifest (or
    its absence) says which run the folder holds, and :func:`_undo` can restore the old one.
    """
    replaced = staging / _REPLACED
    replaced.mkdir()
    if (folder / MANIFEST).exists():
        os.replace(folder / MANIFEST, replaced / MANIFEST)
    for name in old:
        os.replace(folder / name, replaced / name)
    for name in new:
        os.replace(staging / name, folder / name)
    os.replace(staging / MANIFEST, folder / MANIFEST)  # the commit point


def _undo(folder: Path, staging: Path) -> None:
    """Roll back an unfinished :func:`_swap`: new outputs back into staging, old ones out."""
    replaced = staging / _REPLACED
    manifest = json.loads((staging / MANIFEST).read_text(encoding="utf-8"))
    for name in manifest["outputs"]:
        if not (staging / name).exists() and (folder / name).exists():
            os.replace(folder / name, staging / name)
    if replaced.is_dir():
        for entry in os.listdir(replaced):
            os.replace(replaced / entry, folder / entry)


def _recover(folder: Path, name: str) -> bool:
    """Clear a staging folder whose run is gone; False (left alone) while its run is alive."""
    staging = folder / name
    try:
        fd = _open_dir(staging)
    except OSError:
        return False
    try:
        if not _try_lock(fd, wait=False):
            return False
        swapping = (staging / _REPLACED).is_dir()
        committed = not (staging / MANIFEST).exists()
        if swapping and not committed:
            _undo(folder, staging)  # killed between the first and the last move
        shutil.rmtree(staging)
        return True
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------------------------
# leftovers of older evgrid versions: .<name>.tmp-XXXXXXXX beside the output folder
# ---------------------------------------------------------------------------------------------

# What evgrid run and evgrid demo wrote into their staging folder before the manifest existed
# (up to commit fa355d5): the outputs, and the temporaries of their writers: atomic_write's
# mkstemp names ``.NAME.XXXXXXXX.tmp``, the map writer's ``.NAME.tmp-<hex8>``, the bag writer's
# ``.evgrid.bag.tmp-<hex8>.bag`` file and ``.evgrid.tmp-<hex8>/`` or ``.evgrid.mcap.tmp-<hex8>/``
# rosbag2 folders, the demo's ``frames/frame_NNN.png``.
_HEX8 = "[0-9a-f]{8}"
_RAND8 = "[a-z0-9_]{8}"  # tempfile's names: uuid hex (evgrid run) or mkdtemp's alphabet (demo)
_OLD_FILES = ("evgrid.bag", "evgrid.mcap", "objects.csv", "summary.png", "run.gif", "map.yaml",
              "map.pgm", "run.json", "conflict_pairs.png", "metrics.json")
_OLD_NAMES = "|".join(re.escape(n) for n in _OLD_FILES)
_OLD_TOP_FILE = re.compile(
    rf"(?:{_OLD_NAMES})|\.(?:{_OLD_NAMES})\.(?:tmp-{_HEX8}|{_RAND8}\.tmp)"
    rf"|\.evgrid\.bag\.tmp-{_HEX8}\.bag"
)
_OLD_BAG_DIR = re.compile(rf"evgrid|\.evgrid(?:\.mcap)?\.tmp-{_HEX8}")
_OLD_BAG_FILE = re.compile(
    rf"metadata\.yaml|(?:evgrid|\.evgrid(?:\.mcap)?\.tmp-{_HEX8})\.(?:db3|mcap)"
    r"(?:-journal|-wal|-shm)?"
)
_OLD_FRAME_FILE = re.compile(rf"frame_[0-9]{{3,}}\.png|\.frame_[0-9]{{3,}}\.png\.{_RAND8}\.tmp")
_MAGIC = {".png": (b"\x89PNG\r\n\x1a\n",), ".gif": (b"GIF87a", b"GIF89a"),
          ".bag": (b"#ROSBAG V2.0\n",), ".mcap": (b"\x89MCAP0\r\n",), ".pgm": (b"P5",)}
_CSV_HEADER = b"stamp,step,kind,"  # objects.csv's first line, every version


def _old_file_is_evgrids(path: Path, name: str) -> bool:
    """A complete picture has its format's signature; objects.csv starts with evgrid's header."""
    if name.endswith(".tmp") or ".tmp-" in name:
        return True  # a temporary: its name is the proof, its content may be cut short
    with open(path, "rb") as handle:
        head = handle.read(16)
    magic = _MAGIC.get(os.path.splitext(name)[1])
    if magic is not None:  # moved into place complete by those versions, or absent
        return head.startswith(magic)
    if name == "objects.csv":  # written row by row: empty if killed before the first flush
        return head == b"" or head.startswith(_CSV_HEADER[: len(head)])
    return True


def _old_entries(top: Path) -> list[tuple[Path, bool]] | None:
    """Every entry under an old staging folder, deepest first, as (path, is_folder), when all
    are provably evgrid's; None otherwise."""
    uid = os.getuid() if hasattr(os, "getuid") else None
    found: list[tuple[Path, bool]] = []

    def plain(entry: os.DirEntry) -> bool | None:
        """True: a folder, False: a file, None: neither (a link, a socket) or someone else's."""
        st = entry.stat(follow_symlinks=False)
        if uid is not None and st.st_uid != uid:
            return None
        if entry.is_dir(follow_symlinks=False):
            return True
        return False if entry.is_file(follow_symlinks=False) else None

    def scan(folder: Path, file_rule: re.Pattern, dir_rule: re.Pattern | None) -> bool:
        with os.scandir(folder) as entries:
            listed = list(entries)
        for entry in listed:
            kind = plain(entry)
            if kind is None:
                return False
            path = Path(entry.path)
            if kind:  # a folder
                if dir_rule is None or not dir_rule.fullmatch(entry.name):
                    return False
                rule = _OLD_FRAME_FILE if entry.name == "frames" else _OLD_BAG_FILE
                if not scan(path, rule, None):
                    return False
                found.append((path, True))
            else:
                if not file_rule.fullmatch(entry.name) or not _old_file_is_evgrids(
                        path, entry.name):
                    return False
                found.append((path, False))
        return True

    top_dirs = re.compile(rf"frames|{_OLD_BAG_DIR.pattern}")
    try:
        if not scan(top, _OLD_TOP_FILE, top_dirs):
            return None
    except OSError:
        return None
    found.append((top, True))
    return found


def old_staging_leftovers(folder: str | os.PathLike[str]) -> list[Path]:
    """Staging folders that evgrid versions before the manifest left beside ``folder`` and that
    are provably theirs (see the module's point 5).

    Parameters
    ----------
    folder : path-like
        The output folder (``--out``); it need not exist.

    Returns
    -------
    list of Path
        ``.<name>.tmp-<8 characters>`` folders in the folder's parent (for the name as given
        and as resolved), each holding only those versions' outputs and temporaries.
    """
    folder = Path(folder)
    places = set()
    for path in (folder, folder.resolve()):  # demo used the name as given, run the resolved one
        with contextlib.suppress(OSError):
            places.add((path.parent.resolve(), path.name))
    out: list[Path] = []
    for parent, name in sorted(places):
        pattern = re.compile(rf"\.{re.escape(name)}\.tmp-{_RAND8}")
        try:
            with os.scandir(parent) as entries:
                candidates = sorted(e.name for e in entries if pattern.fullmatch(e.name)
                                    and e.is_dir(follow_symlinks=False))
        except OSError:
            continue
        out.extend(parent / c for c in candidates if _old_entries(parent / c) is not None)
    return out


def _remove_old_leftover(path: Path) -> bool:
    """Remove one old staging folder entry by entry; False (and stop) at anything unexpected."""
    entries = _old_entries(path)
    if entries is None:
        return False
    try:
        for entry, is_folder in entries:
            if not is_folder:
                entry.unlink()
        for entry, is_folder in entries:  # deepest first, the folder itself last
            if is_folder:
                entry.rmdir()  # fails if something appeared in it since the check: it stays
    except OSError:
        return False
    return True


# ---------------------------------------------------------------------------------------------
# the public API
# ---------------------------------------------------------------------------------------------


def _listing(names: Iterable[str], limit: int = 4) -> str:
    names = list(names)
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _os_error(err: OSError, option: str, folder: Path) -> OutputError:
    # err.errno is None for OSErrors raised without one: .get then falls back to strerror
    reasons: dict[int | None, str] = {
        errno.EACCES: "permission denied",
        errno.EPERM: "permission denied",
        errno.EROFS: "the file system is read-only",
        errno.ENOSPC: "no space left on the device",
        errno.EDQUOT: "disk quota exceeded",
        errno.ENOTDIR: "a part of the path is a file, not a folder",
        errno.EEXIST: "a part of the path is a file, not a folder",
    }
    reason = reasons.get(err.errno, err.strerror or type(err).__name__)
    return OutputError(f"cannot write into {option} {folder}: {reason}")


class OutputFolder:
    """One run's outputs, staged and committed into a folder all at once (the module's contract).

    Parameters
    ----------
    folder : path-like
        The output folder (``--out``); created, with its parents, if missing.
    outputs : sequence of str
        The names the run writes into the folder: files or folders, no paths. Nothing else can
        be committed.
    force : bool, keyword-only
        Write into a folder that also holds files evgrid did not write (they are left alone).
    option : str, keyword-only
        How the folder is named in error messages (default ``"--out"``).
    command : str, keyword-only
        Recorded in the manifest (for example ``"evgrid run"``).

    Examples
    --------
    A batch of recordings is one folder per recording, each its own contract::

        for bag in bags:
            with OutputFolder(out / bag.stem, ["objects.csv", "run.json"]) as staged:
                write_results(staged.path("objects.csv"), ...)
    """

    def __init__(self, folder: str | os.PathLike[str], outputs: Sequence[str], *,
                 force: bool = False, option: str = "--out", command: str = "evgrid"):
        self.folder = Path(folder)
        self.outputs = tuple(outputs)
        for name in self.outputs:
            if not name or name in (".", "..") or "/" in name or os.sep in name or name in (
                MANIFEST,
            ) or _is_staging(name) or name.startswith("."):
                raise ValueError(f"output names are plain visible names, got {name!r}")
        if len(set(self.outputs)) != len(self.outputs):
            raise ValueError(f"output names repeat: {self.outputs!r}")
        self.force = bool(force)
        self.option = option
        self.command = command
        self.staging: Path | None = None
        self.committed = False
        self.removed_leftovers: tuple[str, ...] = ()
        self.removed_old_leftovers: tuple[Path, ...] = ()  # older versions' .NAME.tmp-* folders
        self._staging_fd: int | None = None
        self._created: Path | None = None
        self._keep_staging = False

    # -- checks --------------------------------------------------------------------------------
    def _refusal(self, seen: OwnedOutputs) -> OutputError | None:
        where = f"{self.option} {self.folder}"
        clash = [n for n in self.outputs if n in seen.foreign]
        if clash:
            changed = [n for n in clash if n in seen.changed]
            what = "changed since evgrid wrote it" if changed and len(changed) == len(clash) else (
                "not written by evgrid"
            )
            return OutputError(
                f"{where} already holds {_listing(clash)}, {what}; evgrid never overwrites "
                "such a file: move it away or choose another folder"
            )
        if seen.foreign and not self.force:
            return OutputError(
                f"{where} holds files evgrid did not write ({_listing(seen.foreign)}); choose "
                "another (new or empty) folder, or pass --force to write beside them (evgrid "
                "then replaces only its own outputs)"
            )
        return None

    def check(self) -> None:
        """Raise the :class:`OutputError` that :meth:`open` would raise, touching nothing."""
        try:
            self._check()
        except OSError as err:
            raise _os_error(err, self.option, self.folder) from None

    def _check(self) -> None:
        folder = self.folder
        if folder.exists() and not folder.is_dir():
            raise OutputError(f"{self.option} {folder} is a file, not a folder; choose a folder")
        for parent in folder.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise OutputError(
                        f"cannot create {self.option} {folder}: {parent} is a file, not a folder"
                    )
                break
        if folder.is_dir():
            seen = inspect_folder(folder)
            if any((folder / name / _REPLACED).is_dir() for name in seen.staging):
                return  # a swap was cut short: only open() can tell, after rolling it back
            problem = self._refusal(seen)
            if problem is not None:
                raise problem

    # -- the life of a run ---------------------------------------------------------------------
    def open(self) -> Path:
        """Check the folder, clear killed runs' leftovers, and create the staging folder.

        Returns
        -------
        Path
            The staging folder: write each output ``name`` to ``staging / name``.

        Raises
        ------
        OutputError
            The folder is refused (see the module's contract) or cannot be written.
        """
        if self.staging is not None:
            return self.staging
        folder = self.folder
        try:
            self.removed_old_leftovers = tuple(
                p for p in old_staging_leftovers(folder) if _remove_old_leftover(p))
            self._check()
            missing = [p for p in (folder, *folder.parents) if not p.exists()]
            folder.mkdir(parents=True, exist_ok=True)
            self._created = missing[-1] if missing else None
            with _folder_lock(folder):
                seen = inspect_folder(folder)
                self.removed_leftovers = tuple(n for n in seen.staging if _recover(folder, n))
                problem = self._refusal(inspect_folder(folder))
                if problem is not None:
                    raise problem
                staging = folder / f"{STAGING_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}"
                staging.mkdir()
                os.chmod(staging, 0o777 & ~current_umask())
                self._staging_fd = _open_dir(staging)
                _try_lock(self._staging_fd, wait=False)  # held until commit or abort
                self.staging = staging
        except OutputError:
            self._remove_created()
            raise
        except OSError as err:
            self._remove_created()
            raise _os_error(err, self.option, folder) from None
        return staging

    def path(self, name: str) -> Path:
        """Where to write output ``name`` (inside the staging folder)."""
        if name not in self.outputs:
            raise ValueError(f"{name!r} is not one of this run's outputs {self.outputs!r}")
        if self.staging is None:
            self.open()
        assert self.staging is not None
        return self.staging / name

    def commit(self) -> list[Path]:
        """Move the staged outputs into the folder at once, replacing evgrid's previous ones.

        Returns
        -------
        list of Path
            The outputs now in the folder.
        """
        if self.staging is None:
            raise RuntimeError("OutputFolder.commit() before open()")
        staging, folder = self.staging, self.folder
        staged = sorted(n for n in os.listdir(staging) if n not in (MANIFEST, _REPLACED))
        extra = [n for n in staged if n not in self.outputs]
        if extra:
            raise RuntimeError(
                f"staged entries {extra!r} are not declared outputs {self.outputs!r}"
            )
        try:
            atomic_write(staging / MANIFEST, (json.dumps(
                _manifest_for(staging, staged, self.command), indent=1) + "\n").encode())
            with _folder_lock(folder), _signals_deferred():
                seen = inspect_folder(folder)
                problem = self._refusal(seen)
                if problem is not None:
                    raise problem
                try:
                    _swap(folder, staging, staged, seen.owned)
                except BaseException:
                    try:
                        _undo(folder, staging)
                    except BaseException:
                        self._keep_staging = True  # the next run into the folder rolls it back
                    raise
                self.committed = True
                with contextlib.suppress(OSError):
                    fd = _open_dir(folder)
                    try:
                        os.fsync(fd)
                    finally:
                        os.close(fd)
        except OSError as err:
            self.abort()
            raise _os_error(err, self.option, folder) from None
        except BaseException:
            self.abort()
            raise
        self._release()
        return [folder / n for n in staged]

    def abort(self) -> None:
        """Drop the staged outputs; the folder keeps what it held (nothing is left behind)."""
        if (self.staging is not None and not self.committed and not self._keep_staging
                and self.staging.exists()):
            shutil.rmtree(self.staging, ignore_errors=True)
        self._release()
        if not self.committed:
            self._remove_created()

    def _release(self) -> None:
        if self.committed and self.staging is not None and self.staging.exists():
            shutil.rmtree(self.staging, ignore_errors=True)  # the replaced outputs
        if self._staging_fd is not None:
            os.close(self._staging_fd)
            self._staging_fd = None

    def _remove_created(self) -> None:
        """Remove the folders :meth:`open` created, if they are still empty."""
        if self._created is None:
            return
        path = self.folder
        while True:
            with contextlib.suppress(OSError):
                path.rmdir()
            if path == self._created or path.parent == path:
                break
            path = path.parent
        self._created = None

    def __enter__(self) -> OutputFolder:
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()

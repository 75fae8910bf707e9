"""Opening the files of run and summary folders, which may come from anyone.

Every reader and writer of a folder's files goes through here, so that the guarantees of
docs/training.md ("Run folders: what is safe to open") hold in one place:

* no file and no directory of a folder is opened through a symbolic link (:class:`LinkError`),
  for reading or for writing; files are opened relative to a directory descriptor that was
  itself opened without following a link;
* what a reader expands is bounded before it is allocated: a file's size against a fixed cap
  or the memory this machine has left (:func:`available_memory`), YAML without aliases and
  with bounded nesting (:func:`load_yaml`), loaded containers checked to be trees of bounded
  size (:func:`check_tree`), so no alias or pickle-memo bomb expands;
* a malformed file is a :class:`FolderError` (a ``ValueError``) naming the file and what is
  wrong, never a traceback.

Only the standard library and PyYAML: the analysis commands import this without torch.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import os
import resource
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

# Caps on what small files may hold: a resolved config is about 2 KB, a status with its
# provenance entries a few KB per resume.
CONFIG_LIMIT = 1 << 20
STATUS_LIMIT = 16 << 20
YAML_DEPTH = 32  # a config nests three levels (agent: {hidden_sizes: [...]}) at most
# Python objects per byte of CSV text: a row of short fields read into lists of strings takes
# about ten times its bytes; a CSV reader refuses a file this many times larger than the
# memory left.
CSV_EXPANSION = 16
# Bounds of a checked tree (:func:`check_tree`): far above any checkpoint xaer writes (some
# thousands of containers, a few KB of strings) and far below what would exhaust memory.
TREE_NODES = 2_000_000
TREE_CHARS = 64 << 20


class LinkError(OSError):
    """A file or directory of a run folder is a symbolic link: refused, not followed."""


class FolderError(ValueError):
    """A file of a run or summary folder that is malformed or larger than it can be; the
    message names the file and what is wrong."""


# -- links -----------------------------------------------------------------------------------


def link_error(path: Path) -> LinkError:
    """The :class:`LinkError` refusing ``path``."""
    return LinkError(f"{path} is a symbolic link; xaer does not open files or folders of a "
                     "run folder through links (remove it, or use another folder)")


def open_no_follow(path: str | Path, flags: int, dir_fd: int | None = None) -> int:
    """``os.open`` that refuses a symbolic link at ``path`` (a :class:`LinkError`); with
    ``dir_fd``, ``path`` is a name in that directory."""
    try:
        return os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644, dir_fd=dir_fd)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise link_error(Path(path)) from None
        raise


def open_dir(path: str | Path, create: bool = False) -> int:
    """A descriptor of the directory ``path``, opened without following a link (a
    :class:`LinkError` when it is one); ``create`` makes it first when missing."""
    path = Path(path)
    if create:
        with contextlib.suppress(FileExistsError):
            os.mkdir(path)
    try:
        return os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENOTDIR) and path.is_symlink():
            raise link_error(path) from None
        raise


def check_no_links(folder: str | Path, names: Iterator[str] | tuple[str, ...],
                   trees: tuple[str, ...] = ()) -> None:
    """Refuse (:class:`LinkError`) a symbolic link at any of ``names`` in ``folder``, or at
    or anywhere below any of ``trees`` (folders such as ``tb/`` that other libraries write by
    path)."""
    folder = Path(folder)
    for name in (*names, *trees):
        if (folder / name).is_symlink():
            raise link_error(folder / name)
    for name in trees:
        for root, dirs, files in os.walk(folder / name):
            for entry in (*dirs, *files):
                if (Path(root) / entry).is_symlink():
                    raise link_error(Path(root) / entry)


def lexists(path: str | Path, dir_fd: int | None = None) -> bool:
    """Whether ``path`` names anything (a link included, not followed)."""
    try:
        os.lstat(path, dir_fd=dir_fd)
    except FileNotFoundError:
        return False
    return True


def is_file(path: str | Path, dir_fd: int | None = None) -> bool:
    """Whether ``path`` is a regular file, without following a link (a link is not one)."""
    try:
        return stat.S_ISREG(os.lstat(path, dir_fd=dir_fd).st_mode)
    except (FileNotFoundError, NotADirectoryError):
        return False


# -- bounded reads ---------------------------------------------------------------------------


def available_memory() -> int:
    """Bytes this process may still allocate: the machine's available memory, within this
    process's address-space limit and its cgroup's memory limit where those are set."""
    limits = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    limits.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    if not limits:
        try:
            limits.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError):
            limits.append(1 << 40)
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        limits.append(max(0, soft - _address_space()))
    for maximum, current in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),):
        try:
            top = Path(maximum).read_text().strip()
            if top != "max":
                limits.append(max(0, int(top) - int(Path(current).read_text())))
        except (OSError, ValueError):
            pass
    return min(limits)


def _address_space() -> int:
    """This process's virtual memory size (what ``RLIMIT_AS`` limits)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _sized(path: Path, fd: int, limit: int, why: str) -> int:
    """The size of the regular file open at ``fd``, refused above ``limit`` bytes."""
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        raise FolderError(f"{path} is not a regular file")
    if info.st_size > limit:
        raise FolderError(f"{path} is {info.st_size:,} bytes, more than {why} "
                          f"({limit:,} bytes); refused unread")
    return info.st_size


def read_bytes(path: str | Path, limit: int, why: str = "such a file holds",
               dir_fd: int | None = None) -> bytes:
    """The bytes of the regular file ``path`` (never through a link), refused unread when
    larger than ``limit`` (``why`` says where the limit comes from)."""
    path = Path(path)
    fd = open_no_follow(path, os.O_RDONLY | os.O_NONBLOCK, dir_fd=dir_fd)
    with os.fdopen(fd, "rb") as f:
        size = _sized(path, fd, limit, why)
        data = f.read(size + 1)
    if len(data) > min(size, limit):
        raise FolderError(f"{path} grew while it was read")
    return data


def read_text(path: str | Path, limit: int, why: str = "such a file holds") -> str:
    """The UTF-8 text of the regular file ``path`` (never through a link), bounded as
    :func:`read_bytes`; bad UTF-8 is a :class:`FolderError` naming the file."""
    data = read_bytes(path, limit, why)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FolderError(f"{path} is not UTF-8 text (byte {exc.start}: {exc.reason})"
                          ) from None


@contextlib.contextmanager
def open_text(path: str | Path, expansion: int = CSV_EXPANSION) -> Iterator[io.TextIOBase]:
    """The regular file ``path`` opened as UTF-8 text for reading, never through a link, and
    refused unread when ``expansion`` times its size exceeds the memory left."""
    path = Path(path)
    fd = open_no_follow(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        _sized(path, fd, available_memory() // expansion,
               f"1/{expansion} of the memory this machine has left")
    except BaseException:
        os.close(fd)
        raise
    with open(fd, encoding="utf-8", newline="") as f:
        yield f


def read_csv_rows(path: str | Path, columns: int | None = None
                  ) -> tuple[list[str], list[list[str]]]:
    """A CSV file's header and its non-empty rows as text (each cut to its first ``columns``
    fields where given), read by :func:`open_text`; a row with more or fewer fields than the
    header (two rows merged by a cut in the wrong place), a field over the CSV limit, bad
    UTF-8 or a NUL byte is a :class:`FolderError` naming the file and line."""
    path = Path(path)
    with open_text(path) as f:
        reader = csv.reader(f)
        try:
            header = next(reader, None) or []
            rows = []
            for row in reader:
                if row and len(row) != len(header):
                    raise FolderError(f"{path}, line {reader.line_num}: {len(row)} fields "
                                      f"where the header has {len(header)}")
                if row:
                    rows.append(row[:columns])
        except csv.Error as exc:
            raise FolderError(f"{path}, line {reader.line_num}: not CSV ({exc})") from None
        except UnicodeDecodeError as exc:
            raise FolderError(f"{path} is not UTF-8 text ({exc.reason} near line "
                              f"{reader.line_num + 1})") from None
    return header, rows


# -- YAML and JSON ---------------------------------------------------------------------------


class _TreeLoader(yaml.SafeLoader):
    """PyYAML's safe loader without aliases (``*name`` refers to an anchored node, so a few
    hundred bytes can name 10^9 nodes: the billion-laughs bomb) and with bounded nesting."""

    _depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:  # noqa: D102 - PyYAML's hook
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "aliases (*name) are not accepted: xaer reads YAML as a plain "
                "tree", event.start_mark)
        self._depth += 1
        try:
            if self._depth > YAML_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f"nested more than {YAML_DEPTH} levels deep",
                    self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def load_yaml(text: str, source: str | Path) -> Any:
    """YAML ``text`` as plain data: no aliases, at most ``YAML_DEPTH`` levels, only the safe
    loader's types; anything else is a :class:`FolderError` naming ``source``."""
    try:
        return yaml.load(text, Loader=_TreeLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())
        raise FolderError(f"{source} is not valid YAML for xaer: {detail[:300]}") from None


def load_json(text: str, source: str | Path) -> Any:
    """JSON ``text`` as plain data; invalid or too deeply nested JSON is a
    :class:`FolderError` naming ``source``."""
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise FolderError(f"{source} is not valid JSON ({type(exc).__name__}: "
                          f"{str(exc)[:200]})") from None


# -- trees -----------------------------------------------------------------------------------


def check_tree(value: Any, source: str | Path, max_nodes: int = TREE_NODES,
               max_chars: int = TREE_CHARS) -> None:
    """Refuse (:class:`FolderError`, naming ``source``) loaded data that is not a tree of
    bounded size: a dict, list or tuple reached twice (what a pickle memo or a YAML alias
    makes, so that printing or copying it expands), more than ``max_nodes`` values, more
    than ``max_chars`` characters of strings and bytes counted at every place they appear,
    a NumPy array of Python objects, or a tensor larger than its storage (a stride-0 view).
    Arrays and tensors are leaves otherwise (their memory is already allocated and bounded
    by the file's size)."""
    seen: set[int] = set()
    stack = [value]
    nodes = chars = 0
    while stack:
        item = stack.pop()
        nodes += 1
        if nodes > max_nodes:
            raise FolderError(f"{source} holds more than {max_nodes:,} values; refused")
        if isinstance(item, str | bytes | bytearray):
            chars += len(item)
            if chars > max_chars:
                raise FolderError(f"{source} holds more than {max_chars:,} characters of "
                                  "strings (counted where each appears); refused")
        elif isinstance(item, dict | list | tuple):
            if not item:
                continue  # empty containers are shared singletons and expand to nothing
            if id(item) in seen:
                raise FolderError(f"{source} refers to one container from several places "
                                  "(a pickle memo or alias), which expands when copied or "
                                  "printed; refused")
            seen.add(id(item))
            if isinstance(item, dict):  # keys and values themselves: the data holds them
                stack.extend(item.keys())
                stack.extend(item.values())
            else:
                stack.extend(item)
        elif getattr(getattr(item, "dtype", None), "hasobject", False):
            raise FolderError(f"{source} holds an array of Python objects; refused")
        elif hasattr(item, "untyped_storage") and \
                item.numel() * item.element_size() > item.untyped_storage().nbytes():
            raise FolderError(f"{source} holds a tensor of {item.numel():,} elements viewing "
                              "a smaller storage (it would expand when copied); refused")

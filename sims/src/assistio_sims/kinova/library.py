"""Build, load and back the emulated SDK library (`kinova_emu.c`).

The C shim is compiled with gcc on first use into a per-user cache directory, one
folder per hash of the source and compiler flags, so a changed shim never loads a stale
build and concurrent processes never see a half-written file. A process registers one
fixed table of ctypes callbacks per loaded library and never frees it: the callbacks
forward to whichever `Backend` is attached, so a driver thread still inside the library
when an emulator stops gets an error code, never a call into freed memory.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

from assistio.errors import ConfigurationError
from assistio_sims.kinova import sdk
from assistio_sims.kinova.sdk import Result

__all__ = [
    "ABI",
    "LIBRARY_NAME",
    "STABLE_NAME",
    "Backend",
    "attach",
    "build",
    "cache_dir",
    "detach",
    "link",
    "load",
]

ABI = 1
SOURCE = "kinova_emu.c"
LIBRARY_NAME = "libassistio_kinova_emu.so"
#: The SDK library's own file name, used for the stable link next to the builds.
STABLE_NAME = "Kinova.API.USBCommandLayerUbuntu.so"
CACHE_ENV = "ASSISTIO_CACHE_DIR"
_FLAGS = (
    "-shared",
    "-fPIC",
    "-O2",
    "-std=c11",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-fvisibility=hidden",
)
_VOID_FUNCTIONS = (
    "InitAPI",
    "CloseAPI",
    "RefresDevicesList",
    "StartControlAPI",
    "StopControlAPI",
    "SetAngularControl",
    "SetCartesianControl",
    "MoveHome",
    "InitFingers",
    "EraseAllTrajectories",
)
_P = ctypes.POINTER
_VOID = ctypes.CFUNCTYPE(ctypes.c_int)
_SIGNATURES: tuple[tuple[str, Any], ...] = (
    *((name, _VOID) for name in _VOID_FUNCTIONS),
    (
        "GetDevices",
        ctypes.CFUNCTYPE(ctypes.c_int, _P(sdk.KinovaDevice), ctypes.c_int, _P(ctypes.c_int)),
    ),
    ("SetActiveDevice", ctypes.CFUNCTYPE(ctypes.c_int, _P(sdk.KinovaDevice))),
    ("SendTrajectory", ctypes.CFUNCTYPE(ctypes.c_int, _P(sdk.TrajectoryPoint), ctypes.c_int)),
    ("GetGlobalTrajectoryInfo", ctypes.CFUNCTYPE(ctypes.c_int, _P(sdk.TrajectoryFIFO))),
    ("GetControlType", ctypes.CFUNCTYPE(ctypes.c_int, _P(ctypes.c_int))),
    ("GetAngular", ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_int, _P(sdk.AngularPosition))),
    ("GetCartesian", ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_int, _P(sdk.CartesianPosition))),
    ("GetAPIVersion", ctypes.CFUNCTYPE(ctypes.c_int, _P(ctypes.c_int))),
)


class _Table(ctypes.Structure):
    """`struct assistio_emu_backend` of kinova_emu.c, slot for slot."""

    _fields_ = [("abi", ctypes.c_int), ("size", ctypes.c_int), *_SIGNATURES]


class Backend(Protocol):
    """What answers the SDK calls; methods are named after the table's slots.

    `call(name, *args)` receives the slot name and the raw ctypes arguments and returns
    the SDK return code; it runs on the caller's thread (usually the driver's).
    """

    def call(self, name: str, *args: Any) -> int: ...


# -- building ---------------------------------------------------------------------------------


def cache_dir() -> Path:
    """Per-user cache: $ASSISTIO_CACHE_DIR, else $XDG_CACHE_HOME/assistio, else ~/.cache."""
    root = os.environ.get(CACHE_ENV)
    if root:
        return Path(root) / "kinova-emu"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "assistio" / "kinova-emu"


def _source() -> bytes:
    return resources.files("assistio_sims.kinova").joinpath(SOURCE).read_bytes()


def build(directory: Path | None = None) -> Path:
    """The compiled shim for the shipped source, compiling it once if needed."""
    source = _source()
    compiler = os.environ.get("CC", "gcc")
    key = hashlib.sha256(source + "\0".join((compiler, *_FLAGS)).encode()).hexdigest()[:16]
    folder = (directory or cache_dir()) / key
    target = folder / LIBRARY_NAME
    if target.is_file():
        return target
    cc = shutil.which(compiler)
    if cc is None:
        raise ConfigurationError(
            f"the Kinova emulator needs a C compiler to build its SDK library: {compiler!r} "
            "is not on PATH (install gcc, e.g. `apt-get install gcc`, or set CC)"
        )
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        src = Path(tmp) / SOURCE
        src.write_bytes(source)
        out = Path(tmp) / LIBRARY_NAME
        proc = subprocess.run(
            [cc, *_FLAGS, "-o", str(out), str(src), "-lpthread"],
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0:
            raise ConfigurationError(
                f"compiling the Kinova emulator library failed ({cc}):\n{proc.stderr.strip()}"
            )
        os.replace(out, target)  # atomic: a concurrent build of the same key is identical
    return target


def link(target: Path, at: Path) -> Path:
    """Point `at` at `target` with a symlink, atomically replacing an older one.

    A symlink, never a copy: dlopen recognises the same file behind another path and
    hands the driver the already loaded library, with the emulator's backend in it.
    """
    at.parent.mkdir(parents=True, exist_ok=True)
    tmp = at.with_name(f".{at.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(target.resolve())
    os.replace(tmp, at)
    return at


# -- loading and dispatch ---------------------------------------------------------------------


class _Dispatcher:
    """The one callback table of a loaded library, forwarding to the attached backend."""

    def __init__(self, library: ctypes.CDLL) -> None:
        self.library = library
        self.backend: Backend | None = None
        self.lock = threading.Lock()
        callbacks = {name: kind(self._slot(name)) for name, kind in _SIGNATURES}
        self.table = _Table(ABI, ctypes.sizeof(_Table), **callbacks)
        register = library.AssistioEmuRegister
        register.argtypes = [_P(_Table)]
        register.restype = ctypes.c_int
        code = register(ctypes.byref(self.table))
        if code != Result.NO_ERROR_KINOVA:
            raise RuntimeError(f"the emulator library refused the backend table (code {code})")

    def _slot(self, name: str) -> Any:
        def slot(*args: Any) -> int:
            backend = self.backend
            if backend is None:
                return int(Result.ERROR_LOAD_COMM_DLL)
            return backend.call(name, *args)

        return slot


_dispatchers: dict[Path, _Dispatcher] = {}
_lock = threading.Lock()


def load(path: Path) -> ctypes.CDLL:
    """Load the library at `path` and register its callback table (once per process)."""
    with _lock:
        key = path.resolve()
        dispatcher = _dispatchers.get(key)
        if dispatcher is None:
            dispatcher = _dispatchers[key] = _Dispatcher(ctypes.CDLL(str(key)))
        return dispatcher.library


def attach(path: Path, backend: Backend) -> None:
    """Answer the SDK calls of the library at `path` with `backend`; one at a time."""
    load(path)
    dispatcher = _dispatchers[path.resolve()]
    with dispatcher.lock:
        if dispatcher.backend is not None and dispatcher.backend is not backend:
            raise ConfigurationError(
                "another emulated Kinova arm already backs the SDK library in this process; "
                "stop it first (the SDK is one library per process)"
            )
        dispatcher.backend = backend


def detach(path: Path, backend: Backend) -> None:
    """Stop answering with `backend`; calls then return ERROR_LOAD_COMM_DLL."""
    dispatcher = _dispatchers.get(path.resolve())
    if dispatcher is None:
        return
    with dispatcher.lock:
        if dispatcher.backend is backend:
            dispatcher.backend = None

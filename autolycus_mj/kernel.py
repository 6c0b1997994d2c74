"""The compiled fluid-force kernel: ``_fluid_kernel.c`` built on first use and loaded with ctypes.

The parameter layout (the ``#define`` offsets of the shared, per-vehicle and effect-state blocks) is declared
once, in Python (:data:`LAYOUT`: the hydrodynamic blocks here, one block per effect slot from the effect
registry, :mod:`autolycus_mj.effects`), and generated into a header that is put in front of the C file at build
time; the effects' C code (declared in their modules) is generated into the hook functions ``afk_water``,
``afk_buoyancy``, ``afk_moment``, ``afk_thrust_map``, ``afk_advance`` at the C file's hook marker. The
effect state (random processes: ``EffectArrays.state``) is advanced every physics step in C as in numpy
(:func:`autolycus_mj.effects.advance_state`). The header carries a hash of the
layout (``AFK_LAYOUT_HASH``); a library is only used if its hash equals :data:`LAYOUT`'s (checked at load, with
the ABI number and the block sizes), so a library built for another layout, even one that only swaps two
one-number slots, is refused.

The C file is a transcription of the numpy reference (:func:`hydrodynamics.generalized_forces`,
:func:`hydrodynamics.applied_wrench`, :func:`frames.body_wrench_to_qfrc`), so that a physics step of the
full model costs about as much as a bare ``mj_step``. It is compiled with the system C compiler
(``$CC``, else ``cc``, ``gcc`` or ``clang``; ``-O3 -ffp-contract=off``) into a cache folder
(``$AUTOLYCUS_MJ_CACHE``, else ``$XDG_CACHE_HOME/autolycus_mj``, else ``~/.cache/autolycus_mj``), under a name
keyed by a hash of the generated source, the flags and the platform; the build goes to a temporary file that is renamed
into place, so parallel processes are safe. The library is only loaded from a folder owned by this user with
mode 0700, if it is owned by this user, not writable by others, and its SHA-256 equals the one its build
recorded beside it (``NAME.so.json``); otherwise it is rebuilt, in a fresh ``mkdtemp`` folder when the cache
folder itself is not private (see :func:`_load`). Without a compiler, or if the build fails, :func:`available` is
False, :data:`unavailable_reason` says why, and the simulator uses numpy. ``AUTOLYCUS_MJ_KERNEL=numpy`` turns
the kernel off.

Stepping in C (:class:`Runner`): the kernel can also loop over physics steps itself, calling ``mj_step`` of the
libmujoco that the ``mujoco`` package has already loaded (found with ``RTLD_NOLOAD``, so it is the same
library instance). Such a call bypasses the Python bindings' error interception, so it is only used where
``mj_step`` has nothing to fail on (see :func:`native_step_safe`) and while no global MuJoCo callback is set
other than to MuJoCo's own (checked in C at every call); otherwise the simulator steps through the bindings.
"""

from __future__ import annotations

import ctypes
import glob
import hashlib
import json
import logging
import os
import platform
import shutil
import stat
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from . import force_terms
from .atomic import sha256_file
from .effects import NSTATE, REGISTRY, STATE_SLOTS
from .hydrodynamics import HydroParams
from .vehicle import MAX_THRUSTERS

__all__ = [
    "LAYOUT",
    "Layout",
    "NPER",
    "NSHARED",
    "NSTATE",
    "Runner",
    "THRUST_GIVEN",
    "THRUST_LAG",
    "THRUST_MAP",
    "available",
    "check",
    "fluid_qfrc",
    "native_step_available",
    "native_step_safe",
    "pack",
    "route_mujoco_log",
    "unavailable_reason",
]

ABI = 11
# The thrust matrix block S_TM is 6 x vehicle.MAX_THRUSTERS (row-major, unused columns 0) and S_NTHR says how many
# thrusters are used (the vehicle file's thruster list: vehicle.Vehicle.thrust_matrix).
THRUST_GIVEN, THRUST_MAP, THRUST_LAG = 0, 1, 2


class Layout:
    """The kernel's parameter layout: ordered ``(macro, size, value)`` blocks of the shared vector, of each
    vehicle's vector and of each vehicle's effect state, with their offsets and a hash of them all."""

    def __init__(self, shared: Sequence[tuple[str, int, Any]], per: Sequence[tuple[str, int, Any]],
                 state: Sequence[tuple[str, int]]) -> None:
        self.shared, self.per, self.state = list(shared), list(per), list(state)
        names = [b[0] for b in (*self.shared, *self.per, *self.state)]
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise ValueError(f"kernel layout: duplicated block name(s) {dup}")
        self.offsets: dict[str, int] = {}
        for blocks in (self.shared, self.per, self.state):
            off = 0
            for b in blocks:
                self.offsets[b[0]] = off
                off += int(b[1])
        self.nshared = sum(int(b[1]) for b in self.shared)
        self.nper = sum(int(b[1]) for b in self.per)
        self.nstate = sum(int(b[1]) for b in self.state)
        text = ";".join(f"{sec}:{b[0]}:{self.offsets[b[0]]}:{b[1]}"
                        for sec, blocks in (("S", self.shared), ("P", self.per), ("E", self.state)) for b in blocks)
        self.hash = int(hashlib.sha256(text.encode()).hexdigest()[:16], 16)

    def swapped(self, a: str, b: str) -> Layout:
        """This layout with blocks ``a`` and ``b`` (of the same section) exchanged (for tests of the check)."""
        for blocks in (self.shared, self.per):
            idx = [i for i, blk in enumerate(blocks) if blk[0] in (a, b)]
            if len(idx) == 2:
                new = list(blocks)
                new[idx[0]], new[idx[1]] = new[idx[1]], new[idx[0]]
                return Layout(new if blocks is self.shared else self.shared, new if blocks is self.per else self.per,
                              self.state)
        raise KeyError(f"blocks {a!r} and {b!r} are not both in one section of the layout")

    def header(self) -> str:
        """The generated C header: the offsets, the block sizes and the hash."""
        lines = ["/* generated by autolycus_mj/kernel.py from its layout and the effect registry: do not edit */",
                 "#include <math.h>", "#include <stddef.h>", "#include <stdint.h>",
                 f"#define AFK_LAYOUT_HASH 0x{self.hash:016x}ULL"]
        for sec, blocks in (("shared", self.shared), ("per-vehicle", self.per), ("effect state", self.state)):
            lines.append(f"/* {sec} block */")
            lines += [f"#define {b[0]} {self.offsets[b[0]]} /* {b[1]} */" for b in blocks]
        lines += [f"#define AFK_NSHARED {self.nshared}", f"#define AFK_NPER {self.nper}",
                  f"#define AFK_NSTATE {self.nstate}", f"#define AFK_NSLOTS {force_terms.MAX_SLOTS}",
                  f"#define AFK_MAX_THRUSTERS {MAX_THRUSTERS}",
                  f"#define AFK_THRUST_FEATURE0 {force_terms.THRUST_FEATURE0}",
                  f"#define AFK_THRUST_FEATURES {MAX_THRUSTERS}"]  # T_<name> of the vehicle's thruster j: id F0 + j
        return "\n".join(lines) + "\n"

    @staticmethod
    def hooks() -> str:
        """The effects' C code, put at ``_fluid_kernel.c``'s hook marker (after its helper functions): each
        effect's ``c_support``, then one function per hook kind calling every effect's statements in
        registry order (the order of the numpy hooks)."""
        kinds = (
            ("c_water", "static inline void afk_water(const double *P, const double *E, double depth, double *cur, "
             "double *dcur) {", "    (void)P; (void)E; (void)depth; (void)cur; (void)dcur;", "}",
             "earth-frame water velocity cur[3] and its depth gradient dcur[3] (both start at 0)"),
            ("c_advance", "static inline void afk_advance(const double *P, double *E) {", "    (void)P; (void)E;", "}",
             "one physics step of the effect state E"),
            ("c_buoyancy", "static inline double afk_buoyancy(const double *P, const double *E, double depth, "
             "double b) {", "    (void)P; (void)E; (void)depth;", "    return b;\n}",
             "the buoyancy b (N) with the effects' changes"),
            ("c_moment", "static inline void afk_moment(const double *P, const double *fw, double *m) {",
             "    (void)P; (void)fw; (void)m;", "}", "restoring moments m[3] (start at 0) from the weight force fw"),
            ("c_thrust_map", "static inline double afk_thrust_map(const double *P, int j, double t) {",
             "    (void)P; (void)j;", "    return t;\n}", "the static thrust map of thruster j"),
        )
        lines = ["/* ---- effect hooks, generated by autolycus_mj/kernel.py from the effect registry ---- */"]
        for e in REGISTRY.values():
            if e.c_support:
                lines.append(f"/* effect {e.name} */" + e.c_support)
        for attr, head, unused, tail, doc in kinds:
            lines += [f"/* {doc} */", head, unused]
            for e in REGISTRY.values():
                code = getattr(e, attr)
                if code:
                    lines.append(f"    /* {e.name} */\n    " + code.strip().replace("\n", "\n    "))
            lines.append(tail)
        return "\n".join(lines) + "\n"


def _padded_thrust_matrix(p: HydroParams) -> np.ndarray:
    tm = np.asarray(p.thrust_matrix, dtype=float)
    out = np.zeros((6, MAX_THRUSTERS))
    out[:, : tm.shape[1]] = tm
    return out.reshape(6 * MAX_THRUSTERS)


def _shared_blocks() -> list[tuple[str, int, Any]]:
    return [
        ("S_MASS", 1, lambda p: [p.rigid.mass]),
        ("S_RG", 3, lambda p: np.asarray(p.rigid.r_g, dtype=float).reshape(3)),
        ("S_INERTIA", 9, lambda p: np.asarray(p.rigid.inertia, dtype=float).reshape(9)),  # row-major, origin
        ("S_RB", 3, lambda p: np.asarray(p.r_b, dtype=float).reshape(3)),
        ("S_NTHR", 1, lambda p: [np.shape(p.thrust_matrix)[1]]),  # thrusters in use (<= MAX_THRUSTERS)
        ("S_TM", 6 * MAX_THRUSTERS, _padded_thrust_matrix),  # 6 x MAX_THRUSTERS row-major, unused columns 0
        ("S_WEIGHT", 1, lambda p: [p.weight]),
    ]


def _per_blocks() -> list[tuple[str, int, Any]]:
    blocks: list[tuple[str, int, Any]] = [
        ("P_MINV", 36, lambda p, dt: p.m_total_inv.reshape(p.n, 36)),  # (M_RB + M_A)^-1
        ("P_MA", 36, lambda p, dt: p.m_a.reshape(p.n, 36)),
        ("P_QUAD", 6, lambda p, dt: p.quad),  # Xuu Yvv Zww Kpp Mqq Nrr
        ("P_CROSS", 2, lambda p, dt: p.cross),  # Mww Nvv
        ("P_LIN", 6, lambda p, dt: p.linear),  # Xu Yv Zw Kp Mq Nr (+ linear_damping effect)
        ("P_BUOY", 1, lambda p, dt: p.buoyancy),  # B = W - ballast
    ]
    for e in REGISTRY.values():  # one block per effect slot, from the effect's module
        for sl in e.slots:
            blocks.append((sl.macro, sl.size, lambda p, dt, v=sl.value: v(p.effects, dt)))
    # (feature id, dof, coefficient) per force term (autolycus_mj/force_terms.py)
    blocks.append(("P_TERMS", 3 * force_terms.MAX_SLOTS, lambda p, dt: force_terms.term_slots(p.effects.terms)))
    return blocks


LAYOUT = Layout(_shared_blocks(), _per_blocks(), [(m, size) for m, _, size in STATE_SLOTS])
NSHARED = LAYOUT.nshared
NPER = LAYOUT.nper
assert NSTATE == LAYOUT.nstate

SOURCE = Path(__file__).with_name("_fluid_kernel.c")
CFLAGS = ("-O3", "-shared", "-fPIC", "-std=c99", "-ffp-contract=off", "-fno-math-errno")

# Global MuJoCo callbacks: if any is set, other than to MuJoCo's own (mjcb_time holds its timer), mj_step may
# call back into Python (whose errors escape through mju_error), so the C stepping loop refuses to run and the
# simulator steps through the bindings.
_GUARDED_GLOBALS = (
    "mjcb_passive",
    "mjcb_control",
    "mjcb_contactfilter",
    "mjcb_sensor",
    "mjcb_time",
    "mjcb_act_dyn",
    "mjcb_act_gain",
    "mjcb_act_bias",
    "mju_user_warning",
    "mju_user_error",
)

unavailable_reason: str | None = None  # why available() is False (None until the first call)
native_step_reason: str | None = None  # why native_step_available() is False

_lib: ctypes.CDLL | None = None
_loaded = False
_mj_step_addr: int | None = None
_guards: ctypes.Array[ctypes.c_void_p] | None = None
_guard_values: ctypes.Array[ctypes.c_void_p] | None = None
_native_loaded = False

_dptr = ctypes.POINTER(ctypes.c_double)


class _Ctx(ctypes.Structure):
    """Mirror of ``afk_ctx`` in the C file."""

    _fields_ = [
        ("n", ctypes.c_int),
        ("thrust_mode", ctypes.c_int),
        ("nparams", ctypes.c_int),
        ("nguards", ctypes.c_int),
        ("limit", ctypes.c_double),
        ("step", ctypes.c_void_p),
        ("m", ctypes.c_void_p),
        ("d", ctypes.c_void_p),
        ("qpos", ctypes.c_void_p),
        ("qvel", ctypes.c_void_p),
        ("qfrc_applied", ctypes.c_void_p),
        ("params", ctypes.c_void_p),
        ("command", ctypes.c_void_p),
        ("thrust", ctypes.c_void_p),
        ("nudot", ctypes.c_void_p),
        ("state", ctypes.c_void_p),
        ("guards", ctypes.c_void_p),
        ("guard_values", ctypes.c_void_p),
        ("bad", ctypes.c_int),
        ("steps", ctypes.c_int),
        ("dt", ctypes.c_double),
    ]


def cache_dir() -> Path:
    """Where the built kernel is kept (it is only loaded from there if that folder is private: see :func:`_load`)."""
    env = os.environ.get("AUTOLYCUS_MJ_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "autolycus_mj"


def _uid() -> int | None:
    return os.getuid() if hasattr(os, "getuid") else None


def _private(path: Path, *, folder: bool) -> str | None:
    """None if ``path`` is a real folder (or regular file) owned by this user that nobody else can write
    (a folder: mode 0700), else the reason it is not."""
    try:
        st = os.lstat(path)
    except OSError as exc:
        return f"{path}: {exc.strerror}"
    kind_ok = stat.S_ISDIR(st.st_mode) if folder else stat.S_ISREG(st.st_mode)
    if not kind_ok:
        return f"{path} is not a {'folder' if folder else 'regular file'} (or is a symbolic link)"
    uid = _uid()
    if uid is not None and st.st_uid != uid:
        return f"{path} is owned by uid {st.st_uid}, not by this user ({uid})"
    bad = 0o077 if folder else 0o022
    if uid is not None and st.st_mode & bad:
        return f"{path} has mode {stat.S_IMODE(st.st_mode):04o}: others can {'enter' if folder else 'write'} it"
    return None


def _private_folder(path: Path) -> str | None:
    """Create ``path`` (mode 0700) if needed; None if it is private, else why not (nothing is loaded from it).

    A folder of ours that others can read but never could write (0755, as an older version made it) is made
    0700; one that others can write (0777, 0775) is not trusted, whatever it holds.
    """
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot create {path}: {exc.strerror}"
    why = _private(path, folder=True)
    if why is not None and _uid() is not None:
        st = os.lstat(path)
        if stat.S_ISDIR(st.st_mode) and st.st_uid == _uid() and not st.st_mode & 0o022:
            try:
                os.chmod(path, 0o700)
                why = _private(path, folder=True)
            except OSError:
                pass
    return why




def _record_path(lib: Path) -> Path:
    return lib.with_name(lib.name + ".json")


def _verified(lib: Path) -> str | None:
    """None if ``lib`` may be loaded: folder and file private and owned by this user, and its SHA-256 equal to
    the one the build recorded beside it (in the same private folder); else why not."""
    for p, folder in ((lib.parent, True), (lib, False), (_record_path(lib), False)):
        why = _private(p, folder=folder)
        if why is not None:
            return why
    try:
        rec = json.loads(_record_path(lib).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return f"{_record_path(lib)}: unreadable build record ({exc})"
    want = rec.get("sha256") if isinstance(rec, dict) else None
    got = sha256_file(lib)
    if want != got:
        return f"{lib}: SHA-256 {got[:16]}... differs from the build record's {str(want)[:16]}..."
    return None


def _compiler() -> str | None:
    cc = os.environ.get("CC")
    if cc and shutil.which(cc):
        return shutil.which(cc)
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


HOOK_MARKER = "/* @AFK_EFFECT_HOOKS@ */"


def _source(layout: Layout) -> bytes:
    """The C source compiled: the generated header (layout, hash), then ``_fluid_kernel.c`` with the effects'
    hook functions (:meth:`Layout.hooks`) at its marker line."""
    text = SOURCE.read_text(encoding="utf-8")
    if text.count(HOOK_MARKER) != 1:
        raise RuntimeError(f"{SOURCE} must hold the line {HOOK_MARKER!r} exactly once")
    return (layout.header() + '#line 1 "_fluid_kernel.c"\n' + text.replace(HOOK_MARKER, layout.hooks())).encode()


def _library_name(src: bytes, cc: str) -> str:
    key = hashlib.sha256()
    for part in (src, " ".join(CFLAGS).encode(), cc.encode(), sys.platform.encode(), platform.machine().encode()):
        key.update(part)
        key.update(b"\0")
    suffix = ".dylib" if sys.platform == "darwin" else ".dll" if sys.platform == "win32" else ".so"
    return f"fluid_kernel-{key.hexdigest()[:16]}{suffix}"


def _build(cc: str, out: Path, layout: Layout) -> None:
    """Compile into a temporary file next to ``out``, then rename it into place (atomic), and record its SHA-256
    in ``out.json`` beside it. ``out``'s folder must be private (see :func:`_private_folder`). The generated
    source is written into that folder too (and removed)."""
    fd, tmp = tempfile.mkstemp(prefix="." + out.stem + ".", suffix=".tmp" + out.suffix, dir=out.parent)
    os.close(fd)
    rec_tmp = tmp + ".json"
    src_tmp = tmp + ".c"
    src = _source(layout)
    try:
        with open(os.open(src_tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "wb") as fh:
            fh.write(src)
        cmd = [cc, *CFLAGS, src_tmp, "-o", tmp, "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if res.returncode != 0:
            raise RuntimeError(f"`{' '.join(cmd)}` failed ({res.returncode}): {res.stderr.strip()[:2000]}")
        os.chmod(tmp, 0o700)  # owner only: nobody else may write what this process will load
        record = {"sha256": sha256_file(tmp), "source_sha256": hashlib.sha256(src).hexdigest(),
                  "cc": cc, "cflags": list(CFLAGS), "abi": ABI, "layout_hash": f"{layout.hash:016x}"}
        with open(os.open(rec_tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "w", encoding="utf-8") as fh:
            json.dump(record, fh, indent=1)
        os.replace(tmp, out)
        os.replace(rec_tmp, _record_path(out))
    finally:
        for f in (tmp, rec_tmp, src_tmp):
            if os.path.exists(f):
                os.unlink(f)


def _clean_stale(folder: Path) -> None:
    """Remove temporary files of builds that were killed (older than an hour) from our private cache folder."""
    import time

    for f in folder.glob(".fluid_kernel-*.tmp*"):
        try:
            if time.time() - f.lstat().st_mtime > 3600:
                f.unlink()
        except OSError:
            pass


load_note: str | None = None  # why the cached kernel was not used, when it was rebuilt elsewhere


def _load(layout: Layout | None = None, folder: Path | None = None) -> ctypes.CDLL:
    """Build (if needed) and load the kernel, only from a private folder and only a verified library.

    The cache folder is used if it is (or can be made) a folder owned by this user with mode 0700; a library
    there is loaded only if it is a regular file owned by this user, not writable by others, whose SHA-256
    matches the record its build wrote beside it; otherwise it is rebuilt there. If the cache folder is not
    private (another user's, world-writable, a symbolic link) or not writable, the kernel is built in a fresh
    ``tempfile.mkdtemp`` folder and loaded from there; :data:`load_note` says why. ``layout`` (default
    :data:`LAYOUT`) and ``folder`` (default :func:`cache_dir`) are for tests.
    """
    global load_note
    layout = LAYOUT if layout is None else layout
    src = _source(layout)
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler found ($CC, cc, gcc, clang)")
    name = _library_name(src, cc)
    folder = cache_dir() if folder is None else Path(folder)
    why = _private_folder(folder)
    path = folder / name
    fresh: Path | None = None
    if why is None:
        _clean_stale(folder)
        if _verified(path) is not None:
            try:
                _build(cc, path, layout)
            except OSError as exc:
                why = f"cannot build in {folder}: {exc}"
    if why is not None:
        load_note = f"not using the kernel cache ({why}); built in a private temporary folder instead"
        fresh = Path(tempfile.mkdtemp(prefix="autolycus_mj-kernel-"))
        path = fresh / name
        _build(cc, path, layout)
    bad = _verified(path)
    if bad is not None:
        if fresh is not None:
            shutil.rmtree(fresh, ignore_errors=True)
        raise RuntimeError(f"refusing to load the fluid kernel: {bad}")
    try:
        lib = ctypes.CDLL(str(path))
    finally:
        if fresh is not None and sys.platform != "win32":  # loaded (or failed): the folder is no longer needed
            shutil.rmtree(fresh, ignore_errors=True)
    check_library(lib, layout, str(path))
    lib.afk_fluid_qfrc.restype = ctypes.c_int
    lib.afk_fluid_qfrc.argtypes = [ctypes.c_int, _dptr, _dptr, _dptr, _dptr, ctypes.c_int, _dptr, _dptr, _dptr,
                                   _dptr]
    lib.afk_check.restype = ctypes.c_int
    lib.afk_check.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double]
    lib.afk_state.restype = None
    lib.afk_state.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.afk_run.restype = ctypes.c_int
    lib.afk_run.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
    lib.afk_rollout.restype = ctypes.c_int
    lib.afk_rollout.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                ctypes.c_void_p]
    return lib


def check_library(lib: ctypes.CDLL, layout: Layout | None = None, where: str = "kernel") -> None:
    """Raise unless the loaded library's ABI number, block sizes, context size and layout hash are ours."""
    layout = LAYOUT if layout is None else layout
    for f in ("afk_abi", "afk_nshared", "afk_nper", "afk_nstate", "afk_ctx_size"):
        getattr(lib, f).restype = ctypes.c_int
    lib.afk_layout_hash.restype = ctypes.c_uint64
    got = (lib.afk_abi(), lib.afk_nshared(), lib.afk_nper(), lib.afk_nstate(), lib.afk_ctx_size())
    want = (ABI, layout.nshared, layout.nper, layout.nstate, ctypes.sizeof(_Ctx))
    if got != want:
        raise RuntimeError(f"{where} has (abi, nshared, nper, nstate, ctx size) = {got}, expected {want}")
    h = int(lib.afk_layout_hash())
    if h != layout.hash:
        raise RuntimeError(f"{where} was built for parameter layout hash {h:016x}, not this layout's "
                           f"{layout.hash:016x}: its #define offsets differ from kernel.LAYOUT")


def available() -> bool:
    """Whether the compiled kernel can be used (builds and loads it on the first call)."""
    global _lib, _loaded, unavailable_reason
    if not _loaded:
        _loaded = True
        if os.environ.get("AUTOLYCUS_MJ_KERNEL", "").strip().lower() == "numpy":
            unavailable_reason = "disabled by AUTOLYCUS_MJ_KERNEL=numpy"
        else:
            try:
                _lib = _load()
            except Exception as exc:  # noqa: BLE001 - any build or load failure means: use numpy
                unavailable_reason = f"{type(exc).__name__}: {exc}"
    return _lib is not None


def _library() -> ctypes.CDLL:
    if not available():
        raise RuntimeError(f"the compiled fluid kernel is unavailable: {unavailable_reason}")
    assert _lib is not None
    return _lib


def _libmujoco() -> ctypes.CDLL:
    """The libmujoco that the ``mujoco`` bindings have already loaded (``RTLD_NOLOAD``: never a new copy)."""
    if not hasattr(os, "RTLD_NOLOAD"):
        raise RuntimeError("this platform has no RTLD_NOLOAD")
    folder = os.path.dirname(mujoco.__file__)
    pattern = "libmujoco*.dylib" if sys.platform == "darwin" else "libmujoco.so*"
    candidates = sorted(glob.glob(os.path.join(folder, pattern)))
    for cand in candidates:
        try:  # only succeeds for the library the bindings have already loaded
            return ctypes.CDLL(cand, mode=os.RTLD_NOLOAD | os.RTLD_NOW)
        except OSError:
            continue
    raise RuntimeError(f"no loaded libmujoco among {candidates}")


MUJOCO_LOGGER = logging.getLogger("autolycus_mj.mujoco")
_WarningFn = ctypes.CFUNCTYPE(None, ctypes.c_char_p)
_warning_cb: Any = None  # the ctypes callback, kept alive while installed
_warning_cb_addr: int | None = None


def _on_mujoco_warning(msg: bytes | None) -> None:
    try:
        MUJOCO_LOGGER.warning("MuJoCo: %s", (msg or b"").decode("utf-8", "replace").strip())
    except Exception:  # noqa: BLE001, S110 - a C callback must never raise
        pass


def route_mujoco_log() -> bool:
    """Send MuJoCo's warnings to Python logging (logger ``autolycus_mj.mujoco``) instead of stdout and a
    ``MUJOCO_LOG.TXT`` in the working directory. Returns whether our handler is installed.

    The handler is a ctypes callback (it takes the GIL itself), so it is also safe inside the C stepping loop,
    which treats it as allowed. A warning handler the user set (``mujoco.set_mju_user_warning``, or any other
    non-NULL pointer) is left alone. MuJoCo errors are not rerouted: the bindings already turn them into
    exceptions, and the C stepping loop only runs models whose step cannot fail (:func:`native_step_safe`).
    """
    global _warning_cb, _warning_cb_addr
    try:
        ptr = ctypes.c_void_p.in_dll(_libmujoco(), "mju_user_warning")
    except Exception:  # noqa: BLE001 - no handle to libmujoco: MuJoCo keeps its own logging
        return False
    if _warning_cb_addr is not None and ptr.value == _warning_cb_addr:
        return True
    if ptr.value is not None or mujoco.get_mju_user_warning() is not None:
        return False
    if _warning_cb is None:
        _warning_cb = _WarningFn(_on_mujoco_warning)
        _warning_cb_addr = ctypes.cast(_warning_cb, ctypes.c_void_p).value
    ptr.value = _warning_cb_addr
    if _guard_values is not None:  # the C loop's guards were set up before: allow our handler there too
        _guard_values[_GUARDED_GLOBALS.index("mju_user_warning")] = _warning_cb_addr
    return True


def native_step_available() -> bool:
    """Whether mj_step of the loaded libmujoco can be called from C (for :class:`Runner`)."""
    global _native_loaded, _mj_step_addr, _guards, _guard_values, native_step_reason
    if not _native_loaded:
        _native_loaded = True
        try:
            lib = _libmujoco()
            _mj_step_addr = ctypes.cast(lib.mj_step, ctypes.c_void_p).value
            ptrs = [ctypes.c_void_p.in_dll(lib, g) for g in _GUARDED_GLOBALS]
            _guards = (ctypes.c_void_p * len(ptrs))(*[ctypes.addressof(p) for p in ptrs])
            # the value allowed besides NULL: MuJoCo's own (the one there unless set from Python)
            # (and our own warning handler, a ctypes callback that takes the GIL itself)
            allowed = [
                _warning_cb_addr if g == "mju_user_warning" and _warning_cb_addr is not None and
                p.value == _warning_cb_addr
                else None if getattr(mujoco, f"get_{g}", lambda: None)() is not None else p.value
                for g, p in zip(_GUARDED_GLOBALS, ptrs, strict=True)
            ]
            _guard_values = (ctypes.c_void_p * len(ptrs))(*allowed)
        except Exception as exc:  # noqa: BLE001
            _mj_step_addr = None
            native_step_reason = f"{type(exc).__name__}: {exc}"
    return _mj_step_addr is not None


def native_step_safe(model: mujoco.MjModel) -> bool:
    """Whether mj_step of this model can be called without the bindings' error interception.

    mj_step raises a MuJoCo error only for a bad model or an exhausted arena (contacts, constraints, plugins);
    a model without possible contacts, constraints, tendons, flexes or plugins uses the same memory every step.
    """
    contacts = bool(np.any(model.geom_contype != 0) or np.any(model.geom_conaffinity != 0))
    contacts = contacts and not (int(model.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_CONTACT))
    return not (
        contacts
        or model.neq
        or model.ntendon
        or model.nflex
        or model.nplugin
        or bool(np.any(model.jnt_limited))
        or bool(np.any(model.dof_frictionloss))
    )


def pack(params: HydroParams, dt: float | None = None, layout: Layout | None = None) -> np.ndarray:
    """The kernel's parameter vector ``[shared | vehicle 0 | vehicle 1 | ...]`` (float64, C-contiguous), block
    by block in :data:`LAYOUT`'s order (the effects' blocks from their modules' ``slots``).

    ``dt`` sets the step-dependent factors (thruster lag ``1 - exp(-dt / tau)``, 1 where tau = 0 or without
    dt; the Gauss-Markov factors of ocean_current).
    """
    layout = LAYOUT if layout is None else layout
    n = params.n
    tm = np.asarray(params.thrust_matrix, dtype=float)
    if tm.ndim != 2 or tm.shape[0] != 6 or not 1 <= tm.shape[1] <= MAX_THRUSTERS:
        raise ValueError(f"the kernel needs a (6, n_thrusters) thrust matrix with 1 <= n_thrusters <= "
                         f"{MAX_THRUSTERS}, got {tm.shape}")
    for name, e in REGISTRY.items():  # per-thruster effect arrays built for another thruster list
        for f in e.thruster_fields:
            width = np.shape(getattr(params.effects, f))[1]
            if width != tm.shape[1]:
                raise ValueError(f"effect {name}: its per-thruster array {f!r} holds {width} thrusters, the thrust "
                                 f"matrix {tm.shape[1]}: build the effect arrays with the vehicle's thruster names")
    shared = np.concatenate([np.asarray(v(params), dtype=float).reshape(size) for _, size, v in layout.shared])
    parts = []
    for macro, size, v in layout.per:
        a = np.asarray(v(params, dt), dtype=float)
        if a.size != n * size:
            raise ValueError(f"kernel block {macro}: {a.shape} values for {n} vehicles x {size}")
        parts.append(a.reshape(n, size))
    per = np.concatenate(parts, axis=1)
    assert shared.shape == (layout.nshared,) and per.shape == (n, layout.nper)
    return np.ascontiguousarray(np.concatenate([shared, per.ravel()]), dtype=np.float64)


def _as_c(a: np.ndarray, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape != shape and a.size == int(np.prod(shape)):
        a = a.reshape(shape)
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {a.shape}")
    return a


def fluid_qfrc(
    qpos: np.ndarray, qvel: np.ndarray, thrust: np.ndarray, packed: np.ndarray, state: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fluid forces of n vehicles: (qfrc (n, 6), nu_dot (n, 6), tau_other (n, 6)).

    qpos (n, 7) and qvel (n, 6) are free-joint states, thrust (n, n_thrusters) the acting thrust, packed from
    :func:`pack`, state (n, NSTATE) the effect state (``EffectArrays.state``; default zeros); same results as
    ``Simulator.forces()`` with the numpy reference (convenience wrapper: it allocates; the simulator calls the C
    function on pre-allocated buffers).
    """
    lib = _library()
    n = (packed.size - NSHARED) // NPER
    if packed.size != NSHARED + n * NPER or n < 1:
        raise ValueError(f"packed parameters have {packed.size} values, not {NSHARED} + n {NPER}")
    qpos = _as_c(qpos, (n, 7), "qpos")
    qvel = _as_c(qvel, (n, 6), "qvel")
    thrust = _as_c(thrust, (n, int(packed[LAYOUT.offsets["S_NTHR"]])), "thrust")
    if NSTATE and state is not None:
        st = _as_c(state, (n, NSTATE), "effect state")
    else:
        st = np.zeros((n, max(NSTATE, 1)))
    packed = np.ascontiguousarray(packed, dtype=np.float64)
    qfrc, nudot, tau = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))

    def p(a: np.ndarray) -> ctypes._Pointer[ctypes.c_double]:
        return a.ctypes.data_as(_dptr)

    rc = lib.afk_fluid_qfrc(n, p(qpos), p(qvel), p(thrust), p(packed), packed.size, p(st), p(qfrc), p(nudot),
                            p(tau))
    if rc != 0:
        raise RuntimeError(f"afk_fluid_qfrc returned {rc}")
    return qfrc, nudot, tau


def check(qpos: np.ndarray, qvel: np.ndarray, limit: float) -> int:
    """-1 if the state is finite and every |qvel| < limit, else the first bad vehicle (as Simulator._check)."""
    lib = _library()
    qpos = np.ascontiguousarray(qpos, dtype=np.float64)
    qvel = np.ascontiguousarray(qvel, dtype=np.float64)
    return int(lib.afk_check(qvel.size // 6, qpos.ctypes.data, qvel.ctypes.data, limit))


class Runner:
    """Pre-bound kernel calls for one MjModel/MjData pair (pointers computed once; MjData arrays do not move).

    ``command``, ``thrust`` and ``nudot`` are this object's own (n, n_thrusters), (n, n_thrusters), (n, 6)
    buffers; ``params`` is replaced with :meth:`set_params` (packed for the same number of thrusters).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, n: int, limit: float,
                 n_thrusters: int = 4) -> None:
        self._lib = _library()
        self.model, self.data, self.n, self.n_thrusters = model, data, n, int(n_thrusters)
        self.command = np.zeros((n, self.n_thrusters))
        self.thrust = np.zeros((n, self.n_thrusters))
        self.nudot = np.zeros((n, 6))
        self.params = np.zeros(NSHARED + n * NPER)
        self.state_buffer = np.zeros((n, max(NSTATE, 1)))
        self._keep = (data.qpos, data.qvel, data.qfrc_applied)  # the arrays whose memory the C side reads
        c = _Ctx()
        c.n = n
        c.limit = limit
        c.m = model._address
        c.d = data._address
        c.qpos = data.qpos.ctypes.data
        c.qvel = data.qvel.ctypes.data
        c.qfrc_applied = data.qfrc_applied.ctypes.data
        c.command = self.command.ctypes.data
        c.thrust = self.thrust.ctypes.data
        c.nudot = self.nudot.ctypes.data
        self.native = native_step_available() and native_step_safe(model)
        if self.native:
            assert _guards is not None and _guard_values is not None
            c.guards = ctypes.addressof(_guards)
            c.guard_values = ctypes.addressof(_guard_values)
            c.nguards = len(_guards)
            c.step = _mj_step_addr
        self._ctx = self.ctx = c
        self._ctx_addr = self.ctx_addr = ctypes.addressof(c)
        self._run = self.run_raw = self._lib.afk_run  # afk_run(ctx_addr, nsteps, stepping)
        self._check = self._lib.afk_check
        self._state = self._lib.afk_state
        self.params[LAYOUT.offsets["S_NTHR"]] = self.n_thrusters
        self.set_params(self.params, THRUST_GIVEN)

    def set_params(self, packed: np.ndarray, thrust_mode: int, state: np.ndarray | None = None) -> None:
        """Use ``packed`` (from :func:`pack`) and the effect state array ``state`` (n, NSTATE), which the C
        steps advance in place (it must stay alive and C-contiguous float64; default: this runner's own)."""
        packed = np.ascontiguousarray(packed, dtype=np.float64)
        if packed.size != NSHARED + self.n * NPER:
            raise ValueError(f"packed parameters for {(packed.size - NSHARED) / NPER} vehicles, not {self.n}")
        if int(packed[LAYOUT.offsets["S_NTHR"]]) != self.n_thrusters:
            raise ValueError(f"packed parameters for {packed[LAYOUT.offsets['S_NTHR']]:g} thrusters, this runner's "
                             f"buffers hold {self.n_thrusters}")
        if state is not None and NSTATE:
            if state.shape != (self.n, NSTATE) or state.dtype != np.float64 or not state.flags.c_contiguous:
                raise ValueError(f"effect state must be a C-contiguous float64 ({self.n}, {NSTATE}) array, got "
                                 f"{state.dtype} {state.shape}")
            self.state_buffer = state
        self._ctx.state = self.state_buffer.ctypes.data
        self.params = packed
        self._ctx.params = packed.ctypes.data
        self._ctx.nparams = packed.size
        self._ctx.thrust_mode = thrust_mode
        self.thrust_mode = thrust_mode

    def forces_to_qfrc_applied(self) -> None:
        """Update the thrust (per thrust mode) and write the fluid forces into qfrc_applied, nudot."""
        rc = self._run(self._ctx_addr, 0, 0)
        if rc < 0:
            raise RuntimeError(f"afk_run returned {rc}")

    def run(self, nsteps: int) -> tuple[int, int]:
        """Step nsteps in C (``native`` must be True): returns (steps taken, bad vehicle or -1), or (-2, -1)
        without stepping if a global MuJoCo callback is set."""
        rc = self._run(self._ctx_addr, nsteps, 1)
        if rc == -1:
            raise RuntimeError("afk_run: parameter size mismatch or no mj_step")
        return rc, self._ctx.bad

    def integrate(self, nsteps: int, dt: float) -> tuple[int, int]:
        """Step nsteps of ``dt`` in C with the kernel's own integrator (MuJoCo's semi-implicit Euler step of a free
        joint, with the kernel's acceleration; no MuJoCo call: only qpos and qvel advance). Returns (steps taken,
        bad vehicle or -1)."""
        self._ctx.dt = dt
        rc = self._run(self._ctx_addr, nsteps, 2)
        if rc < 0:
            raise RuntimeError(f"afk_run(stepping=2) returned {rc}: parameter size mismatch or dt = {dt}")
        return rc, self._ctx.bad

    def rollout(self, steps: np.ndarray, commands: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, int, int]:
        """A command schedule with the kernel's own integrator: for each interval i the state at its start is
        recorded, the command becomes ``commands[i]`` (n, n_thrusters) and ``steps[i]`` steps of ``dt`` are taken.
        Returns (eta, nu) each (k, n, 6) SNAME at the intervals' starts, the intervals completed (k unless a step
        failed the check) and the bad vehicle (or -1)."""
        k = len(steps)
        st = np.ascontiguousarray(steps, dtype=np.intc)
        cmd = np.ascontiguousarray(commands, dtype=np.float64)
        if cmd.shape != (k, self.n, self.n_thrusters):
            raise ValueError(f"commands must have shape {(k, self.n, self.n_thrusters)}, got {cmd.shape}")
        eta, nu = np.empty((k, self.n, 6)), np.empty((k, self.n, 6))
        self._ctx.dt = dt
        rc = self._lib.afk_rollout(self._ctx_addr, k, st.ctypes.data, cmd.ctypes.data, eta.ctypes.data,
                                   nu.ctypes.data)
        if rc < 0:
            raise RuntimeError(f"afk_rollout returned {rc}: parameter size mismatch or dt = {dt}")
        return eta, nu, rc, self._ctx.bad

    def check(self) -> int:
        c = self._ctx
        return int(self._check(self.n, c.qpos, c.qvel, c.limit))

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(eta, nu), each (n, 6), SNAME: as :func:`frames.mujoco_to_sname` of the current state, in C."""
        eta, nu = np.empty((self.n, 6)), np.empty((self.n, 6))
        c = self._ctx
        self._state(self.n, c.qpos, c.qvel, eta.ctypes.data, nu.ctypes.data)
        return eta, nu

    def forces(self, thrust: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tau_other, nu_dot, qfrc) at the current state and the given acting thrust (allocates)."""
        st = self.state_buffer if NSTATE else None
        qfrc, nudot, tau = fluid_qfrc(self.data.qpos, self.data.qvel, thrust, self.params, st)
        return tau, nudot, qfrc

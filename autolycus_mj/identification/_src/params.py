"""Parameters of a fit: hydrodynamic coefficients, effect parameters and per-recording initial velocities.

A fit works in normalised coordinates ``x = (value - start) / scale`` so that one unit is a plausible change
of every parameter; bounds, finite-difference steps and confidence intervals are converted back to SI.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ...effects import REGISTRY, Effects
from ...vehicle import COEFFICIENT_UNITS, NEGATIVE_COEFFICIENTS, Coefficients

THESIS_COEFFICIENTS: tuple[str, ...] = (
    "Xud", "Yvd", "Yrd", "Zwd", "Zqd", "Kpd", "Mqd", "Nrd",
    "Xuu", "Yvv", "Zww", "Kpp", "Mqq", "Mww", "Nrr", "Nvv",
)
ADDED_MASS = frozenset({"Xud", "Yvd", "Yrd", "Zwd", "Zqd", "Kpd", "Mqd", "Nrd"})

# effect parameter -> (lower, upper, scale, typical magnitude of a real effect, finite-difference step): the
# identification facts each effect module declares (autolycus_mj/effects/<name>.py, Param.fit/scale/typical/fd);
# listed for the registry's parameters (the default vehicle's per-thruster ones), effect_param reads any
# vehicle's from the effect (Effect.param: thrust_gain.gain_<name> of every thruster name)
EFFECT_SPEC: dict[str, tuple[float, float, float, float, float]] = {
    f"{name}.{p.name}": (p.fit[0], p.fit[1], p.scale, p.typical, p.fd)
    for name, eff in REGISTRY.items() for p in eff.params
}
# initial state of one recording: (half-range around the start, scale, fd), SI
INIT_SPEC: dict[str, tuple[float, float, float]] = {
    "x": (50.0, 0.1, 1e-3), "y": (50.0, 0.1, 1e-3), "z": (20.0, 0.05, 1e-4),
    "phi": (0.6, 0.01, 1e-5), "theta": (0.6, 0.01, 1e-5), "psi": (math.pi, 0.01, 1e-5),
    "u": (1.0, 0.05, 1e-4), "v": (1.0, 0.05, 1e-4), "w": (1.0, 0.05, 1e-4),
    "p": (2.0, 0.05, 1e-4), "q": (2.0, 0.05, 1e-4), "r": (2.0, 0.05, 1e-4),
}
_ETA = ("x", "y", "z", "phi", "theta", "psi")
_NU = ("u", "v", "w", "p", "q", "r")
INIT_STATE = _ETA + _NU


@dataclass(frozen=True)
class ParamDef:
    """One scalar parameter of a fit (SI)."""

    name: str  # "Xuu", "buoyancy_depth.dB_dz", "init.w@surge"
    kind: str  # "coef" | "effect" | "init"
    start: float
    lower: float
    upper: float
    scale: float
    fd: float  # finite-difference step, SI
    typical: float  # plausible size of a change (used to judge whether the data are sensitive to it)
    neutral: float | None = None  # the value meaning "effect absent"
    rec: int | None = None  # recording index for "init"
    # a measurement of the parameter (an initial state from the recording or the sidecar): a prior residual
    # (value - prior) / prior_sigma joins the fit; None: the parameter is free (an unmeasured initial state)
    prior: float | None = None
    prior_sigma: float | None = None

    @property
    def effect(self) -> str:
        return self.name.split(".")[0]

    @property
    def key(self) -> str:
        return self.name.split(".", 1)[1].split("@")[0] if "." in self.name else self.name


def coefficient_param(name: str, base: Coefficients, start: float | None = None) -> ParamDef:
    """A coefficient with bounds and scale from ``base`` (the prior, e.g. the thesis values), starting at
    ``start`` (default: the base value)."""
    if name not in COEFFICIENT_UNITS:
        raise KeyError(f"unknown coefficient {name!r}; known: {sorted(COEFFICIENT_UNITS)}")
    c0 = float(getattr(base, name))
    s = abs(c0) if c0 != 0 else 1.0
    if name in NEGATIVE_COEFFICIENTS:
        lo, hi = (10.0 * c0, 0.05 * c0) if c0 < 0 else (-10.0 * s, 0.0)
    else:
        lo, hi = c0 - 10.0 * s, c0 + 10.0 * s
    st = c0 if start is None else float(np.clip(start, lo, hi))
    return ParamDef(name, "coef", st, lo, hi, s, 1e-3 * s, 0.2 * s)


def effect_param(name: str, start: float | None = None, *, z_max: float | None = None,
                 thrusters: Sequence[str] | None = None) -> ParamDef:
    """An effect parameter ``EFFECT.PARAM``; a per-thruster one (``thrust_gain.gain_<thruster>``) for any thruster
    name, or with ``thrusters`` (the vehicle's list) only for one of those."""
    eff, _, key = name.partition(".")
    e = REGISTRY.get(eff)
    thruster = e.thruster_of(key) if e is not None else None
    if e is None or (key not in e.parameters and thruster is None):
        raise KeyError(
            f"unknown effect parameter {name!r}; use EFFECT.PARAM with EFFECT_PARAMETERS, e.g. buoyancy_depth.dB_dz"
            + (f"; {eff}'s per-thruster parameters are {e.per_thruster.name}"
               if e is not None and e.per_thruster is not None else "")
        )
    if thrusters is not None and thruster is not None and thruster not in thrusters:
        raise KeyError(f"effect parameter {name!r}: the vehicle has no thruster {thruster!r} (its thrusters: "
                       f"{list(thrusters)}); its parameters are {list(e.parameters_for(thrusters))}")
    p = e.param(key)
    lo, hi, scale, typical, fd = p.fit[0], p.fit[1], p.scale, p.typical, p.fd
    locator = p.locator  # a depth that only locates the effect: no neutral value
    if locator and z_max is not None:
        hi = max(float(z_max), 0.5)
    neutral = None if locator else p.neutral
    s0 = (neutral if neutral is not None else 0.0) if start is None else float(start)
    return ParamDef(name, "effect", float(np.clip(s0, lo, hi)), lo, hi, scale, fd, typical, neutral)


def init_param(component: str, rec: int, rec_name: str, start: float = 0.0, *, prior: float | None = None,
               prior_sigma: float | None = None) -> ParamDef:
    """One component of a recording's initial state (``component`` in eta then nu, SNAME), with the
    measurement of it (where there is one) as a prior of standard deviation ``prior_sigma``."""
    if component not in INIT_SPEC:
        raise KeyError(f"unknown state component {component!r}; known: {list(INIT_SPEC)}")
    b, s, fd = INIT_SPEC[component]
    centre = float(start) if prior is None else float(prior)
    lo, hi = centre - b, centre + b
    if prior is not None and prior_sigma is not None:
        if not (math.isfinite(prior_sigma) and prior_sigma > 0):
            raise ValueError(f"init.{component}@{rec_name}: prior sigma {prior_sigma!r} must be positive")
        s = max(min(s, 3.0 * prior_sigma), 1e-6)
        fd = min(fd, 0.1 * s)
    return ParamDef(f"init.{component}@{rec_name}", "init", float(np.clip(start, lo, hi)), lo, hi, s, fd, s, None,
                    rec, None if prior is None else float(prior), None if prior_sigma is None else float(prior_sigma))


def with_start(d: ParamDef, start: float) -> ParamDef:
    return replace(d, start=float(np.clip(start, d.lower, d.upper)))


class ParamSpace:
    """Maps a normalised parameter vector to simulator inputs (coefficients, effects, initial state)."""

    def __init__(
        self,
        defs: Sequence[ParamDef],
        base_coefficients: Coefficients,
        base_effects: Effects,
    ) -> None:
        names = [d.name for d in defs]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicated parameter(s) in {names}")
        self.defs = list(defs)
        self.base_coefficients = base_coefficients
        self.base_effects = base_effects
        self.start = np.array([d.start for d in defs], dtype=float)
        self.scale = np.array([d.scale for d in defs], dtype=float)
        self.lower = (np.array([d.lower for d in defs]) - self.start) / self.scale
        self.upper = (np.array([d.upper for d in defs]) - self.start) / self.scale
        self.fd = np.array([d.fd for d in defs]) / self.scale
        # prior residual rows: (native - prior) / prior_sigma = (x - mu) * scale / sigma in normalised x
        self.prior_idx = np.array([i for i, d in enumerate(defs) if d.prior is not None and d.prior_sigma], int)
        self.prior_mu = np.array([(defs[i].prior - defs[i].start) / defs[i].scale for i in self.prior_idx])  # type: ignore[operator]
        self.prior_w = np.array([defs[i].scale / defs[i].prior_sigma for i in self.prior_idx])  # type: ignore[operator]
        # build(): the coefficients and effects depend only on the parameters that are not initial states; a
        # Jacobian's start-state columns (most of them) and the recordings of one x share them, so they are built
        # once per distinct value (Effects.from_dict validates every parameter: 13k builds took 9 of 190 s of a
        # profiled diagnosis)
        self._shared = np.array([i for i, d in enumerate(self.defs) if d.kind != "init"], int)
        self._init: dict[int, list[tuple[int, bool, int]]] = {}
        for i, d in enumerate(self.defs):
            if d.kind == "init" and d.rec is not None:
                nu_ = d.key in _NU
                self._init.setdefault(d.rec, []).append((i, nu_, (_NU if nu_ else _ETA).index(d.key)))
        self._built: dict[bytes, tuple[Coefficients, Effects]] = {}

    def prior_residual(self, x: np.ndarray) -> np.ndarray:
        if self.prior_idx.size == 0:
            return np.zeros(0)
        return (np.asarray(x, dtype=float)[self.prior_idx] - self.prior_mu) * self.prior_w

    def __len__(self) -> int:
        return len(self.defs)

    @property
    def names(self) -> list[str]:
        return [d.name for d in self.defs]

    def native(self, x: np.ndarray) -> np.ndarray:
        return self.start + self.scale * np.asarray(x, dtype=float)

    def normalised(self, values: np.ndarray) -> np.ndarray:
        return (np.asarray(values, dtype=float) - self.start) / self.scale

    def affects(self, i: int, rec: int) -> bool:
        d = self.defs[i]
        return d.kind != "init" or d.rec == rec

    def build(
        self, x: np.ndarray, rec: int, eta0: np.ndarray | None = None, nu0: np.ndarray | None = None
    ) -> tuple[Coefficients, Effects, np.ndarray | None, np.ndarray | None]:
        """(coefficients, effects, initial eta, initial nu) of recording ``rec``; the initial state is None
        where the space holds no initial-state parameter of it (the recording's own start is used)."""
        v = self.native(x)
        key = v[self._shared].tobytes()
        built = self._built.get(key)
        if built is None:
            coef: dict[str, float] = {}
            eff = {k: dict(p) for k, p in self.base_effects.as_dict().items()}
            for i in self._shared:
                d = self.defs[i]
                if d.kind == "coef":
                    coef[d.name] = float(v[i])
                else:
                    eff.setdefault(d.effect, {})[d.key] = float(v[i])
            c = self.base_coefficients.replace(**coef) if coef else self.base_coefficients
            built = (c, Effects.from_dict(eff))
            if len(self._built) >= 256:
                self._built.clear()
            self._built[key] = built
        eta = nu = None
        for i, is_nu, k in self._init.get(rec, ()):
            if is_nu:
                if nu is None:
                    nu = np.zeros(6) if nu0 is None else np.array(nu0, dtype=float)
                nu[k] = float(v[i])
            else:
                if eta is None:
                    eta = np.zeros(6) if eta0 is None else np.array(eta0, dtype=float)
                eta[k] = float(v[i])
        return built[0], built[1], eta, nu

    def values(self, x: np.ndarray) -> dict[str, float]:
        return dict(zip(self.names, self.native(x).tolist(), strict=True))


def parse_param_names(text: str | Sequence[str] | None) -> list[str] | None:
    if text is None:
        return None
    items = text.split(",") if isinstance(text, str) else list(text)
    return [s.strip() for s in items if s.strip()]


def effects_with(base: Effects, values: Mapping[str, float]) -> Effects:
    d = {k: dict(v) for k, v in base.as_dict().items()}
    for name, val in values.items():
        if "." in name and not name.startswith("init."):
            e, k = name.split(".", 1)
            d.setdefault(e, {})[k] = float(val)
    return Effects.from_dict(d)

"""An ocean current that varies with depth (a profile table) and in time (first-order Gauss-Markov).

The water velocity (earth frame, SNAME: vx north, vy east, no vertical component) at depth z and time t is

    v(z, t) = profile(z) + g(t)

``profile`` interpolates linearly between three knots ``(z_k, vx_k, vy_k)`` (sorted by depth; constant above the
shallowest and below the deepest). ``g = (gx, gy)`` is a first-order Gauss-Markov process per horizontal
component, with time constant ``tau`` (s) and stationary standard deviation ``sigma`` (m/s): exactly
discretised at the physics step dt, ``g_{k+1} = a g_k + sigma sqrt(1 - a^2) w_k`` with ``a = exp(-dt/tau)``.
It starts from a stationary draw ``g_0 = sigma w_0`` at every reset. The standard normals ``w_k`` are a pure
function of (``seed``, step number, component) (a splitmix64 hash and Box-Muller, the same in numpy and C), so a
run is reproducible from its seed (its whole part) and the numpy and compiled paths draw the same numbers.

Forces: the relative velocity ``nu_r`` (damping, Munk moment, force terms) uses v(z, t); the added-mass
inertia of the water's acceleration includes the body rotation (as for the uniform current) and the depth
gradient seen while changing depth, ``dv/dz * dz/dt``; the Gauss-Markov process's own acceleration (a white-noise
derivative) and the Froude-Krylov force are neglected. Effect state: (gx, gy, step number) per vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ._base import Effect, Param, ParamsList, Slot, StateSlot

K = 3  # knots of the profile table
_G = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_MIX = np.uint64(0xD1B54A32D192ED03)


def _splitmix(x: np.ndarray) -> np.ndarray:
    x = x + _G
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def normal(seed: np.ndarray, step: np.ndarray, comp: int) -> np.ndarray:
    """Standard normal draws (n,) as a pure function of (seed, step, component): the C kernel's afk_oc_normal."""
    with np.errstate(over="ignore"):
        s = np.asarray(seed, dtype=np.float64).astype(np.uint64)
        k = np.asarray(step, dtype=np.float64).astype(np.uint64)
        h1 = _splitmix(s * _MIX + (k * np.uint64(2) + np.uint64(comp)))
        h2 = _splitmix(h1)
    u1 = ((h1 >> np.uint64(11)).astype(np.float64) + 1.0) * 2.0**-53
    u2 = (h2 >> np.uint64(11)).astype(np.float64) * 2.0**-53
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * math.pi * u2)


def profile(z: np.ndarray, vx: np.ndarray, vy: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v (n, 2), dv/dz (n, 2)) of the profile tables (n, K), knots sorted by depth, at ``depth`` (n,)."""
    n = depth.shape[0]
    rows = np.arange(n)
    k = np.clip(np.sum(z[:, : K - 1] <= depth[:, None], axis=1) - 1, 0, K - 2)
    za, zb = z[rows, k], z[rows, k + 1]
    inside = (depth > z[:, 0]) & (depth < z[:, K - 1])
    w = np.where(inside, zb - za, 1.0)
    t = (depth - za) / w
    v = np.empty((n, 2))
    dv = np.zeros((n, 2))
    for j, tab in enumerate((vx, vy)):
        a, b = tab[rows, k], tab[rows, k + 1]
        mid = a + t * (b - a)
        v[:, j] = np.where(inside, mid, np.where(depth <= z[:, 0], tab[:, 0], tab[:, K - 1]))
        dv[:, j] = np.where(inside, (b - a) / w, 0.0)
    return v, dv


def _sorted(ps: ParamsList, what: str) -> np.ndarray:
    out = np.empty((len(ps), K))
    for i, p in enumerate(ps):
        z = np.array([p[f"z{j + 1}"] for j in range(K)])
        vals = np.array([p[f"{what}{j + 1}"] for j in range(K)])
        out[i] = (z if what == "z" else vals)[np.argsort(z, kind="stable")]
    return out


def _water(e: object, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v, dv = profile(e.oc_z, e.oc_vx, e.oc_vy, depth)  # type: ignore[attr-defined]
    g = e.state_block("ocean_current")  # type: ignore[attr-defined]
    cur = np.zeros((depth.shape[0], 3))
    cur[:, 0] = v[:, 0] + g[:, 0]
    cur[:, 1] = v[:, 1] + g[:, 1]
    dcur = np.zeros((depth.shape[0], 3))
    dcur[:, 0:2] = dv
    return cur, dcur


def gm_factors(tau: np.ndarray, sigma: np.ndarray, dt: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) of the exact discretisation g <- a g + b w at step dt (a = 1, b = 0 without dt)."""
    if dt is None:
        return np.ones_like(tau), np.zeros_like(tau)
    a = np.exp(-dt / tau)
    return a, sigma * np.sqrt(1.0 - a * a)


def _init(e: object, block: np.ndarray) -> None:
    sig, seed = e.oc_sigma, e.oc_seed  # type: ignore[attr-defined]
    if not (sig > 0).any():  # no fluctuation anywhere: nothing to draw
        block[:] = 0.0
        return
    zero = np.zeros_like(seed)
    block[:, 0] = sig * normal(seed, zero, 0)
    block[:, 1] = sig * normal(seed, zero, 1)
    block[:, 2] = 0.0


def _advance(e: object, block: np.ndarray, dt: float) -> None:
    on = e.oc_sigma > 0  # type: ignore[attr-defined]
    if not on.any():
        return
    a, b = gm_factors(e.oc_tau, e.oc_sigma, dt)  # type: ignore[attr-defined]
    k = block[:, 2] + 1.0
    seed = e.oc_seed  # type: ignore[attr-defined]
    gx = a * block[:, 0] + b * normal(seed, k, 0)
    gy = a * block[:, 1] + b * normal(seed, k, 1)
    block[on, 0], block[on, 1], block[on, 2] = gx[on], gy[on], k[on]


def _validate(p: Mapping[str, float]) -> None:
    if not p["tau"] > 0:
        raise ValueError(f"ocean_current.tau = {p['tau']} s must be > 0 (the Gauss-Markov time constant)")
    if p["sigma"] < 0:
        raise ValueError(f"ocean_current.sigma = {p['sigma']} m/s must be >= 0")
    s = p["seed"]
    if not 0 <= s < 2.0**53:
        raise ValueError(f"ocean_current.seed = {s!r} must be in [0, 2^53) (its whole part seeds the draws)")


def _starts(dq: Sequence[float] | None, thrust: np.ndarray) -> list[dict[str, float]]:
    # a shear needs depth changes: without them the profile is a uniform current (the current effect)
    if not dq or len({round(float(z), 1) for z in dq}) < 2:
        return []
    return [{"ocean_current.vx1": 0.05 * math.cos(a), "ocean_current.vy1": 0.05 * math.sin(a),
             "ocean_current.vx2": 0.05 * math.cos(a), "ocean_current.vy2": 0.05 * math.sin(a)}
            for a in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)]


def _not_testable(channels: Sequence[str], thrust: np.ndarray) -> str | None:
    return "depth is not measured" if "z" not in channels else None


def _explain(p: Mapping[str, float], c: Mapping[str, float | None], significant: Sequence[str]) -> str:
    def v_ci(v: float, ci: float | None) -> str:
        return f"{v:+.3f}" + (f" ± {ci:.3f}" if ci is not None and math.isfinite(ci) else "")

    # the knots that were fitted or carry a current (a neutral, unfitted knot says nothing)
    knots = [j for j in sorted(range(1, K + 1), key=lambda j: p[f"z{j}"])
             if p[f"vx{j}"] or p[f"vy{j}"] or c.get(f"vx{j}") is not None or c.get(f"vy{j}") is not None]
    parts = []
    for j in knots:
        vx, vy = p[f"vx{j}"], p[f"vy{j}"]
        toward = math.degrees(math.atan2(vy, vx)) % 360
        parts.append(f"{math.hypot(vx, vy):.3f} m/s towards {toward:.0f} deg at {p[f'z{j}']:.1f} m (north "
                     f"{v_ci(vx, c.get(f'vx{j}'))}, east {v_ci(vy, c.get(f'vy{j}'))} m/s)")
    s = "the water current changes with depth: " + ("; ".join(parts) or "no current at any knot")
    if p["sigma"] > 0:
        s += f"; it fluctuates by {p['sigma']:.3f} m/s over about {p['tau']:.0f} s"
    return s


def _params() -> tuple[Param, ...]:
    out: list[Param] = []
    zs = (0.0, 10.0, 50.0)
    zr = ((0.0, 2.0), (4.0, 10.0), (15.0, 30.0))
    for j in range(K):
        out.append(Param(f"z{j + 1}", "m", zs[j], f"depth of profile knot {j + 1}", random=zr[j], fit=(0.0, 200.0),
                         scale=1.0, typical=1.0, fd=1e-2, locator=True))
        for axis, word in (("vx", "north"), ("vy", "east")):
            out.append(Param(f"{axis}{j + 1}", "m/s", 0.0, f"water velocity towards {word} at knot {j + 1}",
                             random=(-0.15, 0.15), fit=(-1.0, 1.0), scale=0.05, typical=0.07, fd=1e-4))
    out += [
        Param("tau", "s", 600.0, "Gauss-Markov time constant of the current's fluctuation", lower=0.0,
              random=(30.0, 300.0), fit=(1.0, 1e5), scale=60.0, typical=60.0, fd=1.0),
        Param("sigma", "m/s", 0.0, "stationary standard deviation of the fluctuation, per horizontal component",
              lower=0.0, random=(0.0, 0.05), fit=(0.0, 0.5), scale=0.02, typical=0.03, fd=1e-4),
        Param("seed", "-", 0.0, "seed of the fluctuation's random numbers (its whole part is used)", lower=0.0,
              random=(0.0, 1e6), fit=(0.0, 2.0**31), scale=1.0, typical=1.0, fd=1.0, integer=True),
    ]
    return tuple(out)


def _active(e: object) -> bool:
    return bool((e.oc_vx != 0.0).any() or (e.oc_vy != 0.0).any() or (e.oc_sigma > 0).any())  # type: ignore[attr-defined]


STATE = (StateSlot("E_OC", 3, "ocean_current: gx, gy (m/s, Gauss-Markov), step number"),)

_C_SUPPORT = r"""
static inline uint64_t afk_oc_mix(uint64_t x) {
    x += 0x9E3779B97F4A7C15ULL;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
    return x ^ (x >> 31);
}
/* standard normal as a pure function of (seed, step, component): ocean_current.normal in numpy */
static inline double afk_oc_normal(double seed, double step, int comp) {
    const uint64_t h1 = afk_oc_mix((uint64_t)seed * 0xD1B54A32D192ED03ULL + ((uint64_t)step * 2ULL + (uint64_t)comp));
    const uint64_t h2 = afk_oc_mix(h1);
    const double u1 = ((double)(h1 >> 11) + 1.0) * 0x1p-53, u2 = (double)(h2 >> 11) * 0x1p-53;
    return sqrt(-2.0 * log(u1)) * cos(2.0 * 3.141592653589793 * u2);
}
/* profile table (knots sorted by depth): v and dv/dz, as ocean_current.profile */
static inline void afk_oc_profile(const double *z, const double *vx, const double *vy, double depth, double *v,
                                  double *dv) {
    const double *tab[2] = {vx, vy};
    const int n = 3;
    if (depth > z[0] && depth < z[n - 1]) {
        int k = 0;
        for (int j = 1; j < n - 1; j++)
            if (z[j] <= depth) k = j;
        const double w = z[k + 1] - z[k], t = (depth - z[k]) / w;
        for (int c = 0; c < 2; c++) {
            const double a = tab[c][k], b = tab[c][k + 1];
            v[c] = a + t * (b - a);
            dv[c] = (b - a) / w;
        }
    } else {
        for (int c = 0; c < 2; c++) {
            v[c] = depth <= z[0] ? tab[c][0] : tab[c][n - 1];
            dv[c] = 0.0;
        }
    }
}
"""

_C_WATER = r"""{
    double v[2], dv[2];
    afk_oc_profile(P + P_OC_Z, P + P_OC_VX, P + P_OC_VY, depth, v, dv);
    cur[0] += v[0] + E[E_OC];
    cur[1] += v[1] + E[E_OC + 1];
    dcur[0] += dv[0];
    dcur[1] += dv[1];
}"""

_C_ADVANCE = r"""if (P[P_OC_SIGMA] > 0.0) {
    const double k = E[E_OC + 2] + 1.0;
    const double gx = P[P_OC_A] * E[E_OC] + P[P_OC_B] * afk_oc_normal(P[P_OC_SEED], k, 0);
    const double gy = P[P_OC_A] * E[E_OC + 1] + P[P_OC_B] * afk_oc_normal(P[P_OC_SEED], k, 1);
    E[E_OC] = gx;
    E[E_OC + 1] = gy;
    E[E_OC + 2] = k;
}"""

EFFECT = Effect(
    name="ocean_current",
    summary="water current varying with depth (3-knot profile table) and in time (first-order Gauss-Markov)",
    params=_params(),
    fields={"oc_z": lambda ps: _sorted(ps, "z"), "oc_vx": lambda ps: _sorted(ps, "vx"),
            "oc_vy": lambda ps: _sorted(ps, "vy"),
            "oc_tau": lambda ps: np.array([p["tau"] for p in ps], dtype=float),
            "oc_sigma": lambda ps: np.array([p["sigma"] for p in ps], dtype=float),
            "oc_seed": lambda ps: np.array([p["seed"] for p in ps], dtype=float)},
    validate=_validate,
    active=_active,
    water=_water,
    state=STATE,
    init_state=_init,
    advance_state=_advance,
    slots=(
        Slot("P_OC_Z", K, lambda e, dt: e.oc_z, "ocean_current: knot depths, sorted"),
        Slot("P_OC_VX", K, lambda e, dt: e.oc_vx, "ocean_current: vx at the knots"),
        Slot("P_OC_VY", K, lambda e, dt: e.oc_vy, "ocean_current: vy at the knots"),
        Slot("P_OC_A", 1, lambda e, dt: gm_factors(e.oc_tau, e.oc_sigma, dt)[0], "exp(-dt / tau)"),
        Slot("P_OC_B", 1, lambda e, dt: gm_factors(e.oc_tau, e.oc_sigma, dt)[1], "sigma sqrt(1 - a^2)"),
        Slot("P_OC_SIGMA", 1, lambda e, dt: e.oc_sigma, "ocean_current.sigma"),
        Slot("P_OC_SEED", 1, lambda e, dt: e.oc_seed, "ocean_current.seed"),
    ),
    c_support=_C_SUPPORT,
    c_water=_C_WATER,
    c_advance=_C_ADVANCE,
    starts=_starts,
    not_testable=_not_testable,
    explain=_explain,
    separating={"current": "runs on opposite headings at two or more depths (a current that changes with depth "
                "shows as a speed over ground that changes with depth)"},
    candidate=False,  # opt in: diagnose(..., candidates=[*CANDIDATES, "ocean_current"])
)

"""The compiled fluid-force kernel against the numpy reference, and the simulator's C backend."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from autolycus_mj import Effects, SimulationDiverged, Simulator, kernel
from autolycus_mj.effects import REGISTRY
from autolycus_mj.vehicle import Coefficients, load_vehicle

needs_kernel = pytest.mark.skipif(
    not kernel.available(), reason=f"compiled fluid kernel unavailable: {kernel.unavailable_reason}"
)

VEHICLE = load_vehicle()
FINAL = VEHICLE.coefficients("final")


def random_coefficients(rng: np.random.Generator) -> Coefficients:
    """The final set, every coefficient scaled by 0.5..2 (signs kept), plus random linear damping."""
    d = {k: v * rng.uniform(0.5, 2.0) for k, v in FINAL.as_dict().items()}
    d.update({k: -rng.uniform(0.0, 3.0) for k in ("Xu", "Yv", "Zw", "Kp", "Mq", "Nr")})
    return Coefficients(**d)


def random_effects(rng: np.random.Generator, *, current: bool = True, lag: bool = False) -> Effects:
    """Every registered effect (autolycus_mj.effects.REGISTRY) drawn from its randomisation range, except the
    thruster lag and dead time (which choose the kernel's thrust mode: see make_pair) and, with ``current``
    False, every effect that moves the water (the kernel's no-current branch)."""
    values: dict[str, dict[str, float]] = {}
    for name, eff in REGISTRY.items():
        if name in ("thruster_lag", "thruster_deadtime") or (eff.water is not None and not current):
            continue
        values[name] = eff.randomise(rng)
    if lag:
        values["thruster_lag"] = REGISTRY["thruster_lag"].randomise(rng)
    return Effects(values)


def make_pair(
    n: int, seed: int, *, lag: bool = False, deadtime: bool = False, dt: float | None = None
) -> tuple[Simulator, Simulator]:
    rng = np.random.default_rng(seed)
    coeffs = [random_coefficients(rng) for _ in range(n)]
    # vehicle 0 without current: the kernel's no-current branch
    effects = [random_effects(rng, current=i > 0, lag=lag and i % 2 == 0) for i in range(n)]
    if deadtime:
        effects = [e.with_effect("thruster_deadtime", delay=0.03 * (i + 1)) for i, e in enumerate(effects)]
    ballast = rng.uniform(-0.3, 0.6, n)
    kw = dict(coefficients=coeffs, n=n, effects=effects, ballast=ballast, dt=dt)
    return Simulator(backend="c", **kw), Simulator(backend="numpy", **kw)


def random_state(sim: Simulator, rng: np.random.Generator) -> None:
    n = sim.n
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    qpos = np.column_stack([rng.normal(size=(n, 2)), -rng.uniform(0.0, 4.0, n), q])
    qvel = np.column_stack([rng.normal(scale=0.4, size=(n, 3)), rng.normal(scale=0.5, size=(n, 3))])
    sim.data.qpos[:] = qpos.ravel()
    sim.data.qvel[:] = qvel.ravel()
    sim.thrust = rng.uniform(-1.75, 1.75, size=(n, 4))


def assert_close(a: np.ndarray, b: np.ndarray, rel: float) -> None:
    scale = max(1.0, float(np.max(np.abs(b))))
    assert np.max(np.abs(a - b)) <= rel * scale, f"max diff {np.max(np.abs(a - b)):.3g} (scale {scale:.3g})"


@needs_kernel
@pytest.mark.parametrize("n", [1, 7])
def test_forces_match_numpy_reference(n: int) -> None:
    c, ref = make_pair(n, seed=n)
    rng = np.random.default_rng(100 + n)
    for _ in range(25):
        random_state(c, rng)
        ref.data.qpos[:] = c.data.qpos
        ref.data.qvel[:] = c.data.qvel
        ref.thrust = c.thrust.copy()
        got, want = c.forces(), ref.forces()
        for g, w in zip(got, want, strict=True):
            assert g.shape == w.shape == (n, 6)
            assert_close(g, w, 1e-10)


@needs_kernel
def test_fluid_qfrc_function_matches_reference() -> None:
    c, ref = make_pair(3, seed=11)
    rng = np.random.default_rng(12)
    random_state(ref, rng)
    packed = kernel.pack(ref.params, ref.dt)
    assert packed.shape == (kernel.NSHARED + 3 * kernel.NPER,)
    qfrc, nudot, tau = kernel.fluid_qfrc(ref.data.qpos, ref.data.qvel, ref.thrust, packed, ref.params.effects.state)
    tau_ref, nudot_ref, qfrc_ref = ref.forces()
    assert_close(qfrc, qfrc_ref, 1e-10)
    assert_close(nudot, nudot_ref, 1e-10)
    assert_close(tau, tau_ref, 1e-10)
    with pytest.raises(ValueError):
        kernel.fluid_qfrc(ref.data.qpos, ref.data.qvel, ref.thrust, packed[:-1])


def _run_schedule(sim: Simulator, nsteps: int, rng: np.random.Generator) -> list[tuple[np.ndarray, ...]]:
    out = []
    done = 0
    while done < nsteps:
        sim.set_command(rng.uniform(-1.75, 1.75, size=(sim.n, 4)))
        k = min(50, nsteps - done)
        sim.step(k)
        done += k
        eta, nu = sim.state()
        out.append((eta, nu, sim.nu_dot.copy(), sim.thrust.copy(), np.array([sim.t])))
    return out


@needs_kernel
@pytest.mark.parametrize(("n", "lag", "deadtime"), [(1, False, False), (3, True, False), (2, True, True)])
def test_trajectory_c_equals_numpy(n: int, lag: bool, deadtime: bool) -> None:
    c, ref = make_pair(n, seed=20 + n, lag=lag, deadtime=deadtime)
    for sim in (c, ref):
        sim.reset(np.array([0.0, 0.0, 1.0, 0.05, -0.1, 0.3]), np.array([0.1, 0.02, 0.03, 0.05, -0.02, 0.04]))
    traj_c = _run_schedule(c, 500, np.random.default_rng(5))
    traj_ref = _run_schedule(ref, 500, np.random.default_rng(5))
    assert c.t == pytest.approx(5.0)
    for rec_c, rec_ref in zip(traj_c, traj_ref, strict=True):
        for a, b in zip(rec_c, rec_ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    # the thruster state stays consistent with the acting thrust
    np.testing.assert_allclose(c.thruster_state.thrust, ref.thruster_state.thrust, atol=1e-12)


@needs_kernel
def test_single_steps_equal_batched_steps_and_bindings_loop() -> None:
    """step() one at a time, step(k) in C, and the bindings loop (forced by a Python callback) agree."""
    sims = [Simulator(backend="c") for _ in range(3)]
    for s in sims:
        s.set_command([1.0, 1.4, 0.6, -0.5])
        s.reset(nu=np.array([0.1, 0.0, 0.0, 0.02, 0.0, 0.05]))
    for _ in range(120):
        sims[0].step()
    sims[1].step(120)
    assert sims[1]._runner is not None and sims[1]._runner.native
    mujoco.set_mjcb_control(lambda m, d: None)
    try:
        sims[2].step(120)
    finally:
        mujoco.set_mjcb_control(None)
    ref = sims[1].state()
    for s in (sims[0], sims[2]):
        for a, b in zip(s.state(), ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


@needs_kernel
def test_set_parameters_and_dt_change_take_effect() -> None:
    c = Simulator(backend="c")
    ref = Simulator(backend="numpy")
    for sim in (c, ref):
        sim.set_command([1.0, 1.0, 0.5, 0.5])
        sim.step(50)
        sim.set_parameters(effects=Effects({"thruster_lag": {"tau": 0.3}, "buoyancy_offset": {"dB": 0.2}}))
        sim.step(50)
        sim.model.opt.timestep = 0.005
        sim.step(50)
    for a, b in zip(c.state(), ref.state(), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
    np.testing.assert_allclose(c.thrust, ref.thrust, atol=1e-12)


@pytest.mark.parametrize("backend", ["numpy", pytest.param("c", marks=needs_kernel)])
def test_absurd_velocity_raises_with_time(backend: str) -> None:
    sim = Simulator(backend=backend)
    with pytest.raises(ValueError, match=r"p = 100.0 rad/s"):  # refused where it enters (issue 10)
        sim.reset(nu=np.array([0.0, 0.0, 0.0, 100.0, 0.0, 0.0]))
    sim.reset()
    sim.data.qvel[3] = 100.0  # set behind the simulator's back: 100 rad/s roll stays above the runaway limit
    with pytest.raises(SimulationDiverged, match=r"t = 0\.0100 s \(vehicle 0\): speed above") as info:
        sim.step(10)
    assert info.value.t == pytest.approx(0.01)


@pytest.mark.parametrize("backend", ["numpy", pytest.param("c", marks=needs_kernel)])
def test_unstable_coefficients_diverge_at_the_same_time(backend: str) -> None:
    """Quadratic surge damping 100x the fitted value is unstable for explicit Euler at dt = 0.05 s."""
    coeffs = dataclasses.replace(FINAL, Xuu=FINAL.Xuu * 100)
    sim = Simulator(coefficients=[FINAL, coeffs, FINAL], n=3, dt=0.05, backend=backend)
    sim.reset(nu=np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(SimulationDiverged, match=r"\(vehicle 1\)") as info:
        sim.step(1000)
    ref = Simulator(coefficients=[FINAL, coeffs, FINAL], n=3, dt=0.05, backend="numpy")
    ref.reset(nu=np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(SimulationDiverged) as info_ref:
        ref.step(1000)
    assert info.value.t == info_ref.value.t
    assert f"t = {info_ref.value.t:.4f} s" in str(info.value)
    assert 0 < info.value.t < 50


@needs_kernel
def test_check_flags_bad_states() -> None:
    qpos = np.tile([0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0], 3)
    qvel = np.zeros(18)
    assert kernel.check(qpos, qvel, 50.0) == -1
    qvel[13] = np.nan
    assert kernel.check(qpos, qvel, 50.0) == 2
    qvel[13] = 0.0
    qvel[7] = -60.0
    assert kernel.check(qpos, qvel, 50.0) == 1
    qvel[7] = 0.0
    qpos[2] = np.inf
    assert kernel.check(qpos, qvel, 50.0) == 0


def test_backend_argument() -> None:
    assert Simulator(backend="numpy").backend == "numpy"
    with pytest.raises(ValueError, match="backend"):
        Simulator(backend="fortran")
    assert Simulator().backend == ("c" if kernel.available() else "numpy")


def _python(code: str, env: dict[str, str]) -> str:
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


_PROBE = (
    "from autolycus_mj import Simulator, kernel\n"
    "print(kernel.available(), Simulator().backend, kernel.unavailable_reason)\n"
    "try:\n    Simulator(backend='c')\nexcept RuntimeError as e:\n    print('raised', e)\n"
)


def test_env_var_forces_numpy() -> None:
    out = _python(_PROBE, {**os.environ, "AUTOLYCUS_MJ_KERNEL": "numpy"})
    assert out.startswith("False numpy disabled by AUTOLYCUS_MJ_KERNEL=numpy")
    assert "raised" in out


def test_no_compiler_falls_back_to_numpy(tmp_path: os.PathLike[str]) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "AUTOLYCUS_MJ_KERNEL")}
    env.update(PATH=str(tmp_path), AUTOLYCUS_MJ_CACHE=str(tmp_path))  # an empty cache and no compiler on PATH
    out = _python(_PROBE, env)
    assert out.startswith("False numpy RuntimeError: no C compiler found")
    assert "raised" in out


@needs_kernel
def test_builds_into_a_fresh_cache(tmp_path: os.PathLike[str]) -> None:
    env = {k: v for k, v in os.environ.items() if k != "AUTOLYCUS_MJ_KERNEL"}
    env["AUTOLYCUS_MJ_CACHE"] = str(tmp_path)
    out = _python(_PROBE, env)
    assert out.startswith("True c None")
    files = sorted(os.listdir(tmp_path))  # no temporary files left over: the library and its build record
    assert len(files) == 2 and files[0].startswith("fluid_kernel-") and files[1] == files[0] + ".json", files


@needs_kernel
def test_replaced_mjdata_is_followed() -> None:
    c, ref = Simulator(backend="c"), Simulator(backend="numpy")
    for sim in (c, ref):
        sim.set_command([1.0, 1.0, 0.3, 0.3])
        sim.step(20)
        new = mujoco.MjData(sim.model)
        new.qpos[:] = sim.data.qpos
        new.qvel[:] = sim.data.qvel
        new.time = sim.data.time
        mujoco.mj_forward(sim.model, new)
        sim.data = new
        sim.step(20)
    for a, b in zip(c.state(), ref.state(), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    for a, b in zip(c.forces(), ref.forces(), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)

"""Mystery runs whose physics is *not* in labkit's catalogue (``labkit mystery --outside``), and their keys.

For the open-world exercise of lesson 07: the diagnosis cannot name such physics (no effect of the
catalogue is it), so it must say that the model still fails and where (``unexplained``); the student then
writes the torque as a user effect (:mod:`labkit.motor.effects.user`) and watches the error fall.

The kinds it can draw (kept out of :data:`labkit.motor.effects.CATALOGUE` and the registry on purpose, so
that no search ever tries them):

======================  ==========================================================================
kind                    physics
======================  ==========================================================================
``magnet_brake``        an eddy-current brake (a magnet held near the metal disc) for part of the run:
                        ``T = -c_b omega`` between ``t_on`` and ``t_off`` [s], 0 otherwise;
                        ``c_b`` 0.006-0.015 N m s/rad (a sixth to a third of the EMG30's electrical damping
                        ``K_s^2 / R_a``), on for 20-35 % of the run from 25-45 % of it
``torsion_spring``      a coil spring between the load and the frame, relaxed at the start:
                        ``T = -k (theta - theta_0)``, ``k`` 0.002-0.005 N m/rad, ``theta_0`` the start angle
``cold_grease``         a gearbox started cold: its grease thins as it warms, so an extra viscous drag
                        fades over the run, ``T = -dB_cold exp(-t / tau_warm) omega``, ``dB_cold``
                        0.006-0.012 N m s/rad (a sixth to a third of the electrical damping), ``tau_warm``
                        15-30 % of the run
======================  ==========================================================================

The motor, load, excitation and sensor noise are those of :func:`labkit.discovery.mystery.make_mystery`
for the same seed (drawn with effect ``none``); the extra torque is added to the same simulation (0.5 ms
steps), and the sensors read the new trajectory with the same noise.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from labkit.errors import ParameterError
from labkit.motor.effects.base import Param
from labkit.motor.effects.user import make_effect
from labkit.motor.model import MotorModel
from labkit.motor.params import MotorParams
from labkit.motor.sim import simulate_arrays
from labkit.discovery.mystery import CURRENT_LSB, TRUTH_DT, make_mystery

#: What ``--outside`` can draw (see the module docstring).
OUTSIDE_KINDS = ("magnet_brake", "torsion_spring", "cold_grease")


def _magnet_brake(omega, theta, i, u, t, c_b, t_on, t_off):
    return -c_b * omega if t_on <= t <= t_off else 0.0


def _torsion_spring(omega, theta, i, u, t, k_spring, theta_0):
    return -k_spring * (theta - theta_0)


def _cold_grease(omega, theta, i, u, t, dB_cold, tau_warm):
    return -dB_cold * math.exp(-t / tau_warm) * omega


_PHYSICS = {
    "magnet_brake": (_magnet_brake, "T = -c_b omega for t_on <= t <= t_off (an eddy-current brake held near the disc)",
                     (Param("c_b", "N m s/rad", 0.01, (0.0, 1.0), (0.006, 0.015), "brake damping"),
                      Param("t_on", "s", 0.0, (0.0, 1e4), (0.0, 1e4), "brake applied"),
                      Param("t_off", "s", 0.0, (0.0, 1e4), (0.0, 1e4), "brake released"))),
    "torsion_spring": (_torsion_spring, "T = -k_spring (theta - theta_0) (a coil spring between the load and the frame)",
                       (Param("k_spring", "N m/rad", 0.003, (0.0, 1.0), (0.002, 0.005), "spring stiffness"),
                        Param("theta_0", "rad", 0.0, (-1e4, 1e4), (-1e4, 1e4), "angle where the spring is relaxed"))),
    "cold_grease": (_cold_grease, "T = -dB_cold exp(-t / tau_warm) omega (cold grease thinning as the gearbox warms)",
                    (Param("dB_cold", "N m s/rad", 0.01, (0.0, 1.0), (0.006, 0.012), "extra viscous drag at the start"),
                     Param("tau_warm", "s", 10.0, (0.1, 1e4), (0.1, 1e4), "time constant of the warming"))),
}
_CLASSES: dict[str, type] = {}


def outside_effect(kind: str):
    """The (unregistered) effect class simulating ``kind``."""
    if kind not in _CLASSES:
        fn, summary, params = _PHYSICS[kind]
        _CLASSES[kind] = make_effect("torque", f"outside_{kind}", fn, params, summary=summary, register_it=False)
    return _CLASSES[kind]


def draw_outside(kind: str, rng: np.random.Generator, duration: float, theta0: float) -> dict:
    """The parameters of ``kind`` drawn in their ranges (module docstring) for a run of ``duration`` [s]."""
    if kind == "magnet_brake":
        start = float(rng.uniform(0.25, 0.45)) * duration
        length = float(rng.uniform(0.20, 0.35)) * duration
        return {"c_b": float(rng.uniform(0.006, 0.015)), "t_on": round(start, 2), "t_off": round(start + length, 2)}
    if kind == "cold_grease":
        return {"dB_cold": float(rng.uniform(0.006, 0.012)), "tau_warm": round(float(rng.uniform(0.15, 0.30)) * duration, 2)}
    return {"k_spring": float(rng.uniform(0.002, 0.005)), "theta_0": float(theta0)}


def make_outside_mystery(kind: str = "random", seed: int = 0, *, n_samples: int = 3000,
                         sample_time: float | None = None, with_current: bool = False) -> tuple[pd.DataFrame, dict]:
    """A realistic run with physics outside the catalogue, and its key (``effect`` ``"outside"``, ``outside``:
    the kind, its parameters and its equation).

    Parameters
    ----------
    kind : str
        One of :data:`OUTSIDE_KINDS` or ``"random"`` (drawn from the seed).
    seed, n_samples, sample_time, with_current
        As :func:`labkit.discovery.mystery.make_mystery` (the same seed gives the same motor, excitation, noise).
    """
    if kind != "random" and kind not in OUTSIDE_KINDS:
        raise ParameterError(f"unknown outside physics {kind!r}; use one of {list(OUTSIDE_KINDS)!r} or 'random'.")
    df, key = make_mystery("none", seed, n_samples=n_samples, sample_time=sample_time, with_current=with_current)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 20261218]))
    drawn_kind = str(OUTSIDE_KINDS[int(rng.integers(len(OUTSIDE_KINDS)))])   # drawn always
    kind = drawn_kind if kind == "random" else kind
    motor = MotorParams(**{k: (int(v) if k == "counts_per_rev" else v) for k, v in key["motor"].items()})
    t, u = df["t"].to_numpy(float), df["u"].to_numpy(float)
    base = simulate_arrays(MotorModel(motor), u, t, dt=TRUTH_DT)
    values = draw_outside(kind, rng, float(t[-1] - t[0]), float(base["theta"][0]))
    truth = simulate_arrays(MotorModel(motor, (outside_effect(kind)(**values),)), u, t, dt=TRUTH_DT)
    # the same sensors, reading the new trajectory: the speed's noise, the counter's phase, the current's noise
    noise = df["omega"].to_numpy(float) - base["omega"]
    out = df.copy()
    out["omega"] = np.round(truth["omega"] + noise, 5)
    cpr = int(key["motor"]["counts_per_rev"])
    phase = float(key["noise"]["count_phase"])
    out["counts"] = np.floor(truth["theta"] * (cpr / (2 * math.pi)) + phase + 1e-9).astype(np.int64)
    if with_current:
        i_noise = df["i"].to_numpy(float) - base["i"]
        out["i"] = np.round(np.round((truth["i"] + i_noise) / CURRENT_LSB) * CURRENT_LSB, 5)
    out.attrs.update(df.attrs)
    out.attrs["source"] = "labkit mystery (simulated measurement; what is hidden is in the instructor's key)"
    fn, physics, _ = _PHYSICS[kind]
    key.update({"effect": "outside", "effects": [], "params": {}, "params_by_effect": {},
                "outside": {"kind": kind, "params": values, "physics": physics,
                            "rms_change": float(np.sqrt(np.mean((truth["omega"] - base["omega"]) ** 2)))}})
    return out, key


def write_outside_mystery(out, kind: str = "random", seed: int = 0, *, key_out=None, command: str | None = None,
                          force: bool = False, **kwargs):
    """:func:`make_outside_mystery` written as :func:`labkit.discovery.mystery.write_mystery` writes a mystery:
    the CSV and its key (with the CSV's SHA-256), an existing file refused unless ``force``, both written to
    temporary files and renamed into place."""
    import json

    from labkit.discovery.mystery import mystery_outputs, sha256_of
    from labkit.measurement.files import write_measurement
    from labkit.safefiles import atomic_path

    out, key_path, named_key = mystery_outputs(out, key_out, force)
    df, key = make_outside_mystery(kind, seed, **kwargs)
    with atomic_path(out, force=force, what="mystery file") as tmp_csv:
        write_measurement(df, tmp_csv, comment="labkit measurement: simulated EMG30 run (labkit mystery)",
                          float_format="%.6g")
        key.update({"file": out.name, "sha256": sha256_of(tmp_csv), **({"command": command} if command else {})})
        with atomic_path(key_path, force=force, what="answer key", named=named_key) as tmp_key:
            tmp_key.write_text(json.dumps(key, indent=2) + "\n", encoding="utf-8")
    return out, key_path

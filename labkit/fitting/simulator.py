"""Repeated simulations of one measurement's input, for fitting loops (:class:`Simulator`).

The same computation as :func:`labkit.motor.sim.simulate_arrays` on the measurement's
sample times, with the zero-order-hold grid prepared once, and the outputs sent through
the same sensor path as the data's speed (:func:`labkit.measurement.sensors.sense_like`).
"""

from __future__ import annotations

import math

import numpy as np

from labkit.motor import kernel
from labkit.motor.model import MotorModel
from labkit.measurement.data import Data
from labkit.measurement.sensors import sense_like

#: Internal integration step of the fits [s] (at most; see :func:`fit_dt`).
FIT_DT = 1e-3


def fit_dt(sample_time: float) -> float:
    """Internal step for fitting data sampled every ``sample_time`` [s]: 1 ms, or 2 ms from 20 ms samples.

    The kernel is exact for the linear part at any step; the step only limits how
    finely stick/slip instants and the current limit are resolved, which 10 steps
    per sample do well enough, at half the cost for slowly sampled runs.
    """
    return 2e-3 if sample_time >= 0.02 - 1e-9 else FIT_DT


class Simulator:
    """Repeated simulations of one measurement's input (for fitting loops).

    The same computation as :func:`labkit.motor.sim.simulate_arrays` with ``t`` = the
    sample times, with the zero-order-hold grid prepared once. Models whose
    effects depend on the shaft angle (``uses_angle``) are re-anchored to the
    measured angle every ``anchor_s`` seconds: the angle the encoder reports
    (to 1/360 turn) feeds the angle-dependent torque, while speed and current
    are never reset (still a pure simulation of the dynamics).
    """

    def __init__(self, data: Data, dt: float | None = None, anchor_s: float = 0.5) -> None:
        self.data = data
        self.fixed_dt = dt
        self.anchor_s = anchor_s
        self.evaluations = 0
        self.theta0 = float(data.theta[0]) if data.theta is not None else 0.0
        self._grids: dict[float, tuple] = {}
        # the internal step also resolves the input: a decimated run keeps its full-rate command
        self.base_ts = min(data.sample_time, float(np.median(np.diff(data.input_t))))
        self._use(dt if dt is not None else fit_dt(self.base_ts))

    def dt_for(self, model: MotorModel) -> float:
        """Internal step for ``model``: :func:`fit_dt`, but 1 ms when the model reproduces encoder
        counts (the counter must tick within the same sample as the real one)."""
        if self.fixed_dt is not None:
            return self.fixed_dt
        if any(e.fit_stages for e in model.effects):
            return min(FIT_DT, fit_dt(self.base_ts))
        return fit_dt(self.base_ts)

    def _use(self, dt: float) -> None:
        if dt not in self._grids:
            t = self.data.t
            t0 = t[0]
            n = max(1, math.ceil((t[-1] - t0) / dt - 1e-9))
            tau = t0 + dt * np.arange(n)
            t_in, u_in = self.data.input_t, self.data.input_u
            idx = np.searchsorted(t_in, tau + 1e-9 * dt, side="right") - 1
            v_cmd = np.ascontiguousarray(u_in[np.clip(idx, 0, t_in.size - 1)])
            pos = (t - t0) / dt
            k = np.clip(np.floor(pos + 1e-9).astype(np.int64), 0, n)
            frac = np.clip(pos - k, 0.0, 1.0)
            grid = tuple(np.empty(m) for m in (n, n + 1, n + 1, n + 1))
            self._grids[dt] = (v_cmd, k, frac, np.minimum(k + 1, n), n, grid)
        self.dt = dt
        self.v_cmd, self.k, self.frac, self.k1, self.n, self.grid = self._grids[dt]

    def _at(self, g: np.ndarray) -> np.ndarray:
        return g[self.k] + self.frac * (g[self.k1] - g[self.k])

    def run(self, model: MotorModel, before_sense=None) -> dict:
        """Simulate ``model`` on the measurement's input; outputs at the sample times.

        ``before_sense(out)``, if given, sees the outputs before the effects' sensor stages.
        """
        self.evaluations += 1
        self._use(self.dt_for(model))
        pc = model.coefficients()
        coef = pc.to_array(self.dt)
        hooks = pc.hooks()
        state = np.zeros(kernel.N_STATE)
        state[kernel.S_THETA] = self.theta0
        state[kernel.S_STUCK] = 1.0
        state[kernel.S_TIME] = self.data.t[0]
        buf = kernel.delay_buffer(coef)
        gv, gi, gw, gth = self.grid
        gi[0], gw[0], gth[0] = 0.0, 0.0, self.theta0
        anchored = self.data.theta is not None and any(getattr(e, "uses_angle", False) for e in model.effects)
        if not anchored:
            kernel.advance(coef, hooks, state, buf, self.v_cmd, self.dt, gv, gi[1:], gw[1:], gth[1:])
        else:
            step = max(1, int(round(self.anchor_s / self.data.sample_time)))
            starts = self.k[::step]
            theta_meas = self.data.theta[::step]
            for j, a in enumerate(starts):
                b = starts[j + 1] if j + 1 < starts.size else self.n
                if b <= a:
                    continue
                state[kernel.S_THETA] = theta_meas[j]
                kernel.advance(coef, hooks, state, buf, self.v_cmd[a:b], self.dt, gv[a:b], gi[a + 1:b + 1],
                               gw[a + 1:b + 1], gth[a + 1:b + 1])
            # the output angle is the simulated one (speed integrated), not the anchored one
            gth[1:] = self.theta0 + np.cumsum(0.5 * (gw[1:] + gw[:-1]) * self.dt)
        if hooks is not None:
            from labkit.motor.effects.user import check_outputs

            check_outputs(model, float(self.data.t[0]), self.dt, self.v_cmd, gw, gth, gi)
        cpr = model.params.counts_per_rev
        out = {"t": self.data.t, "u": self.data.u, "omega": self._at(gw), "theta": self._at(gth),
               "i": self._at(gi), "v": gv[np.minimum(self.k, self.n - 1)]}
        out["counts"] = np.floor(out["theta"] * (cpr / (2 * math.pi)) + 1e-9).astype(np.int64)
        if before_sense is not None:
            before_sense(out)
        for e in model.effects:
            e.sense(out, counts_per_rev=cpr, dt=self.data.sample_time)
        # the same sensor path as the data's speed (labkit.measurement.sensors)
        sense_like(self.data, out, counts_effect=any(e.fit_stages for e in model.effects))
        return out



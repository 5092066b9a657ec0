"""Lesson 07's last exercise: physics the catalogue does not have (a ``labkit mystery --outside`` file).

The student reads where the base model still fails (:func:`where_it_fails`: the ``unexplained`` check of
:mod:`labkit.discovery.unexplained`, in words, with its regions), writes the torque as a user effect
(:func:`labkit.motor.effects.torque_effect`), refits (:func:`refit_with`) and sees whether the error fell
to the noise; :func:`outside_results` is what the lesson exports for ``labkit grade``. Every verdict comes
from the student's own file and fit; nothing here names the hidden physics.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np

from labkit.discovery.unexplained import ResidualCheck, check_residual
from labkit.errors import LabkitError
from labkit.fitting.add_effect import fit_with_effect
from labkit.fitting.output_error import FitResult
from labkit.lessons.printing import say
from labkit.measurement.data import as_data
from labkit.motor.effects.user import SIGNALS, UserEffect

#: the RMSE counts as "at the noise" up to this many times the noise floor (issue 17)
AT_THE_NOISE = 1.2


def where_it_fails(data, fit: FitResult) -> ResidualCheck:
    """Print what the model leaves unexplained (its error over the noise floor, and where) and return the check.

    Said without a ✓ or ✗: those mark a check of the student's answer, and this is a finding about the
    base model (that it fails is the exercise's starting point, not the student's mistake)."""
    chk = check_residual(as_data(data), fit)
    say(chk.words() + ".", hang=2)
    return chk


@dataclass
class Refit:
    """The student's effect refitted: the fit (``None`` before an answer), the residual check, the floor [rad/s]."""

    fit: FitResult | None
    check: ResidualCheck | None
    floor: float
    ratio: float | None

    @property
    def at_the_noise(self) -> bool:
        return self.ratio is not None and self.ratio <= AT_THE_NOISE


def _written(effect, data) -> bool:
    """Whether the student's torque is anything but zero on the data's own states (at its default values)."""
    args = [p.default for p in effect.parameters]
    th = data.theta if data.theta is not None else np.zeros_like(data.t)
    for k in range(0, data.n, max(1, data.n // 400)):
        state = (float(data.omega[k]), float(th[k]), 0.0, float(data.u[k]), float(data.t[k]))
        try:
            if effect.function(*state, *args) != (state[3] if effect.kind == "voltage" else 0.0):
                return True
        except Exception:  # the student's code: the fit reports it with the state (labkit.motor.effects.user)
            return True
    return False


def refit_with(data, base: FitResult, effect) -> Refit:
    """Add the student's ``effect`` (the class ``@torque_effect`` made) to ``base``, refit everything, and print
    the RMSE before and after against the noise floor, ✓ when it fell to within 1.2x the floor."""
    data = as_data(data)
    floor = float(check_residual(data, base).floor.get("speed", float("nan")))
    if effect is Ellipsis or effect is None:
        say("✗ No answer yet: write your torque in the function above and set MY_EFFECT = my_torque "
            "(the name of your decorated function), then run this cell again.", hang=2)
        return Refit(None, None, floor, None)
    if not (isinstance(effect, type) and issubclass(effect, UserEffect)):
        say(f"✗ MY_EFFECT must be the function you decorated with @torque_effect(...), got {effect!r:.60}.", hang=2)
        return Refit(None, None, floor, None)
    if not _written(effect, data):
        say(f"✗ {effect.function.__name__} returns 0 at every state of your run: write your torque [N m] as a "
            f"function of {', '.join(SIGNALS)} and your parameter(s), then run the cell above and this one.", hang=2)
        return Refit(None, None, floor, None)
    try:
        fit = fit_with_effect(data, base, effect.name)
    except LabkitError as exc:
        say(f"✗ {exc}", hang=2)
        return Refit(None, None, floor, None)
    chk = check_residual(data, fit)
    ratio = fit.rmse / floor
    values = ", ".join(f"{p.name} = {fit.params[p.name]:.4g} {p.unit}" for p in effect.parameters)
    fall = f"the RMSE went from {base.rmse:.4g} to {fit.rmse:.4g} rad/s, {ratio:.3g}x the noise floor ({floor:.3g} rad/s)"
    if ratio <= AT_THE_NOISE:
        say(f"✓ {fall}: your effect explains what was left ({values}).", hang=2)
    elif fit.rmse < 0.95 * base.rmse:
        say(f"✗ {fall}: better, but not yet the noise ({values}). What is left: {chk.words()}.", hang=2)
    else:
        say(f"✗ {fall}: your torque does not explain what was left ({values}). Look again at where the error is.", hang=2)
    return Refit(fit, chk, floor, ratio)


def outside_results(base: FitResult, refit: Refit, effect) -> dict:
    """The values lesson 07 exports as ``07-outside-physics``: the base fit's RMSE and parameters, the noise
    floor, the student's RMSE and parameters, and the effect's source as text (kept for the instructor to
    read: the grader never runs it). Missing answers are ``...`` (exported as missing)."""
    answered = refit.fit is not None
    source = ...
    if answered:
        try:
            source = inspect.getsource(effect.function)
        except (OSError, TypeError):
            source = f"{effect.name} (source not available)"
    return {
        "rmse_before": base.rmse, "params_before": base.params, "noise_floor": refit.floor,
        "rmse_after": refit.fit.rmse if answered else ...,
        "effect": effect.name if answered else ...,
        "effect_params": {p.name: refit.fit.params[p.name] for p in effect.parameters} if answered else ...,
        "effect_source": source,
    }

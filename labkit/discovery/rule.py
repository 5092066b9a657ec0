"""The verdict rule of ``labkit diagnose``, as pure functions (numbers in, decisions out).

Kept apart from the fitting so that every part of the rule is pinned by unit tests
(``tests/test_rule.py``) and mutation testing can run over this file alone.

The rule
--------
For a model with ``k`` fitted parameters and residual sum of squares ``SSE``, the
Bayesian information criterion with Gaussian errors is ``BIC = N ln(SSE/N) + k ln N``
(Schwarz, 1978). Output-error residuals are correlated, so ``N`` is replaced by the
effective sample size ``N_eff = N (1 - rho1) / (1 + rho1)``
(:func:`labkit.fitting.residuals.effective_samples`). Adding effects to a model
changes it by::

    dBIC = N_eff ln(SSE_new / SSE_old) + (k_new - k_old) ln(N_eff)        (delta_bic)

The second term is the parameter penalty: every extra parameter must buy at least
``ln N_eff`` (about 8 for 3,000 samples) of fit. An addition is **accepted** only if

* ``dBIC < -10`` (:data:`BIC_THRESHOLD`, "very strong" evidence on the scale of
  Kass & Raftery, 1995), **and**
* it lowers the RMSE by at least 5 % (:data:`MIN_IMPROVEMENT`): an improvement too
  small to see on a plot is not a diagnosis (a fixed datasheet ``L_a/R_a`` a little off
  lets a sub-millisecond delay gain 1-3 % on data with no hidden effect)    (passes)

Models are **ranked** by dBIC (most negative first), except that a model with fewer
parameters whose dBIC is within 10 (:data:`OCCAM_MARGIN`) of the best takes first
place: the evidence cannot separate them, so the simpler explanation wins   (rank)

Two explanations are **equivalent** (the run cannot decide between them) when their
predictions differ by less than the noise (RMS of the difference below the noise's
standard deviation) and the fit alone, ``N_eff |ln(SSE_a / SSE_b)|``, differs by less than
:data:`OCCAM_MARGIN`   (equivalent)

An encoder that resolves only every ``factor``-th declared count shows in the data's
lattice, not in a residual (the model's counter phase cannot follow a shaft whose angle
wanders by more than a count). Its evidence is the probability of ``n_moving`` count
changes that are all multiples of ``factor`` under the declared encoder::

    dBIC = -2 n_moving ln(factor) + ln N                                  (lattice_delta_bic)

and it is accepted on the same threshold, ``dBIC < -10``.

Is anything left? The residual against the noise
------------------------------------------------
After the search, the final model's residual is judged channel by channel (speed; current when
logged) by :mod:`labkit.discovery.unexplained` on two numbers:

* the **level**, ``ratio``: its RMS over the noise floor the sensor alone leaves (a counts-per-sample
  speed's rounding ``q / sqrt(6)``, an angle's rounding through the differentiator, a measured
  speed's or a current's own noise);
* the **whiteness**: whether it follows the input. A correct model's residual is coloured by
  disturbances and can sit well above the sensor floor, but it is independent of the input; missing
  physics is a function of it. For each family of functions of the input through the fitted model
  (direction, speed, voltage, current, acceleration, angle, time windows, reversals) a partial F-test
  asks whether it predicts the residual beyond the residual's own last three values; ``log10_p`` is
  the log10 of its p-value times the number of families (Bonferroni), ``r2`` the adjusted partial
  R^2 (the share of the unpredicted residual the family explains).

A family is **followed** when ``log10_p < LOG10_P_MAX`` and ``r2 > R2_MIN``  (follows_input)
A channel's residual **is the noise** unless ``ratio > NOISE_RATIO`` and it follows a family (residual_is_noise)

If any channel's residual is not the noise, the model still fails: the verdict is ``unexplained``
when no effect passed (never ``none``), and the chain's first effect otherwise, with ``unexplained``
set beside it.

A declared value contradicts the data
-------------------------------------
A value the file declares (``# J:``) and does not hold (``# fixed:``) that the final fit moves by
more than ``DECLARED_Z`` of its standard errors **and** more than ``DECLARED_REL`` of the declared
value is reported as contradicted (:func:`contradicts`): a declared value is itself a measurement,
known to about 10 % (datasheet tolerances; lesson 02's inertia from the geometry), so a fit that
moves it further is evidence that the model, or the value, is wrong.
"""

from __future__ import annotations

import math
from typing import Protocol, Sequence, TypeVar

#: dBIC below which an addition counts as evidence (Kass & Raftery 1995: "very strong" beyond 10).
BIC_THRESHOLD = -10.0
#: a model with fewer parameters whose dBIC is within this of the best one ranks first.
OCCAM_MARGIN = 10.0
#: smallest relative RMSE reduction that counts as a diagnosis (5 %).
MIN_IMPROVEMENT = 0.05

#: the level above which a residual is not the noise: its RMS over the RMS noise floor.
NOISE_RATIO = 2.0
#: a family of functions of the input is followed when the log10 of its (Bonferroni) p-value is below this ...
LOG10_P_MAX = -6.0
#: ... and it explains more than this share of the unpredicted residual (adjusted partial R^2).
R2_MIN = 0.02
#: an episode: somewhere the residual's RMS over EPISODE_S seconds is this many times its typical level.
EPISODE_RATIO = 4.0
#: the window of the episode test [s]
EPISODE_S = 0.5
#: a declared value is contradicted when the fit moves it by more than this many standard errors ...
DECLARED_Z = 3.0
#: ... and by more than this fraction of the declared value (a declared value is known to about 10 %).
DECLARED_REL = 0.10

RULE = ("an effect is added when dBIC = N_eff ln(SSE_new/SSE_old) + dk ln(N_eff) < -10 and the RMSE falls "
        ">= 5 %; models are ranked by dBIC, a simpler one within 10 of the best first (N_eff = N (1 - rho1)/"
        "(1 + rho1)); the verdict is the first effect of the best chain of accepted additions that also passes "
        "against each smaller model of its effects, else none; an encoder coarser than declared is read from the "
        "data's lattice (dBIC = -2 n_moving ln(factor) + ln N < -10); a load below the Coulomb friction is named "
        "asymmetric_friction, the same model; the final residual is the noise unless its RMS is > 2x the noise floor "
        "and it follows the input (some function of the input through the model predicts it beyond its own past: "
        "partial F-test, Bonferroni p < 1e-6, adjusted partial R^2 > 0.02): then the model still fails, and the "
        "verdict is unexplained when no effect passed (never none); a declared value the fit moves by > 3 standard "
        "errors and > 10 % is contradicted")


class Scored(Protocol):
    """Anything the rule can rank: a number of parameters ``k``, a ``delta_bic`` and an ``rmse``."""

    k: int
    delta_bic: float
    rmse: float


T = TypeVar("T", bound=Scored)


def delta_bic(sse_new: float, sse_old: float, k_new: int, k_old: int, n_eff: float) -> float:
    """``N_eff ln(SSE_new / SSE_old) + (k_new - k_old) ln(N_eff)``: negative when the new model is better.

    Parameters
    ----------
    sse_new, sse_old : float
        Residual sums of squares [(rad/s)^2] of the new and the old model (same data).
    k_new, k_old : int
        Numbers of fitted parameters.
    n_eff : float
        Effective number of independent residuals (>= 2).
    """
    ratio = max(sse_new, 1e-300) / max(sse_old, 1e-300)
    return float(n_eff * math.log(ratio) + (k_new - k_old) * math.log(n_eff))


def lattice_delta_bic(n_moving: int, factor: float, n: int) -> float:
    """Evidence that an encoder resolves only every ``factor``-th declared count, from its lattice.

    Under the declared resolution, the count gained in a sample where the shaft moves is, modulo
    ``factor``, about equally likely to be any of ``factor`` values, so ``n_moving`` gains that are all
    multiples of ``factor`` have probability ``factor ** -n_moving``; the coarser encoder (one more
    parameter, the factor) predicts them with certainty::

        dBIC = -2 n_moving ln(factor) + ln(n)          (lattice_delta_bic)

    on the same scale as :func:`delta_bic` (``N ln SSE`` is ``-2 ln L`` up to a constant).

    Parameters
    ----------
    n_moving : int
        Samples whose count changed.
    factor : float
        Declared counts per count the data show (>= 2).
    n : int
        Samples of the run (the parameter penalty ``ln n``).
    """
    return float(-2.0 * n_moving * math.log(factor) + math.log(max(n, 1)))


def improvement(rmse_new: float, rmse_old: float, floor: float = 0.0) -> float:
    """Relative RMSE reduction ``1 - RMSE_new / RMSE_old`` (0.3 = 30 % lower); 0 when ``RMSE_old`` is 0.

    ``floor`` [same unit] is the part of the RMSE no model can explain because the sensor makes it (the
    rounding of a counts-per-sample speed, ``q / sqrt(6)``); the reduction is then that of the rest,
    ``1 - sqrt(RMSE_new^2 - floor^2) / sqrt(RMSE_old^2 - floor^2)`` (0 when ``RMSE_old`` is not above the
    floor): at 1 ms, a 1,200-count encoder's speed steps are 5.2 rad/s and its rounding alone is
    2.1 rad/s RMS, so an effect that explains half of the rest lowers the plain RMSE by only a few %.
    """
    excess_old = rmse_old * rmse_old - floor * floor
    if not (rmse_old > 0 and excess_old > 0):
        return 0.0
    return 1.0 - math.sqrt(max(rmse_new * rmse_new - floor * floor, 0.0) / excess_old)


def passes(dbic: float, gain: float) -> bool:
    """True when an addition is accepted: ``dbic < BIC_THRESHOLD`` and ``gain >= MIN_IMPROVEMENT``."""
    return dbic < BIC_THRESHOLD and gain >= MIN_IMPROVEMENT


def rank(items: Sequence[T]) -> list[T]:
    """Items sorted by ``delta_bic`` (then ``rmse``); the simplest item within :data:`OCCAM_MARGIN` of the
    best that has fewer parameters than the best takes first place."""
    ordered = sorted(items, key=lambda c: (c.delta_bic, c.rmse))
    if len(ordered) > 1:
        lead = ordered[0]
        simpler = [c for c in ordered[1:] if c.k < lead.k and c.delta_bic < lead.delta_bic + OCCAM_MARGIN]
        if simpler:
            first = min(simpler, key=lambda c: (c.k, c.delta_bic))
            ordered.remove(first)
            ordered.insert(0, first)
    return ordered


def equivalent(difference_rms: float, noise_std: float, sse_a: float, sse_b: float, n_eff: float) -> bool:
    """True when two explanations cannot be told apart by the run.

    ``difference_rms`` [rad/s] is the RMS of the difference of their predictions and
    ``noise_std`` [rad/s] the measurement noise: the predictions must agree within the
    noise, and the evidence of the fit alone, ``|N_eff ln(SSE_a / SSE_b)|`` (dBIC without
    the parameter penalty), must be below :data:`OCCAM_MARGIN`. Which of the two is named
    is then left to :func:`rank` (the simpler one first).
    """
    evidence = abs(n_eff * math.log(max(sse_a, 1e-300) / max(sse_b, 1e-300)))
    return difference_rms < noise_std and evidence < OCCAM_MARGIN


def follows_input(log10_p: float, r2: float) -> bool:
    """True when a residual follows a family of functions of the input: ``log10_p < LOG10_P_MAX`` (the
    log10 of the family's partial F-test p-value, Bonferroni-corrected) and ``r2 > R2_MIN`` (its adjusted
    partial R^2)."""
    return log10_p < LOG10_P_MAX and r2 > R2_MIN


def is_episode(episode: float) -> bool:
    """True when the residual's largest local RMS over :data:`EPISODE_S` is at least ``EPISODE_RATIO``
    times its typical local RMS where the shaft moves."""
    return episode >= EPISODE_RATIO


def residual_is_noise(ratio: float, log10_p: float, r2: float, episode: float = 1.0) -> bool:
    """True when a channel's residual is consistent with the noise: not (``ratio > NOISE_RATIO`` and
    (it follows the input, :func:`follows_input` of its strongest family's ``log10_p`` and ``r2``, or it
    has an episode, :func:`is_episode`)). ``ratio`` is the RMS residual over the RMS noise floor; a NaN
    ratio counts as noise (nothing to judge)."""
    return not (ratio > NOISE_RATIO and (follows_input(log10_p, r2) or is_episode(episode)))


def contradicts(declared: float, fitted: float, stderr: float) -> bool:
    """True when a fit moves a declared value beyond its uncertainty: ``|fitted - declared|`` above
    :data:`DECLARED_Z` standard errors ``stderr`` and above :data:`DECLARED_REL` of ``|declared|``
    (all in the parameter's unit; a NaN standard error counts as unknown, i.e. 0)."""
    gap = abs(fitted - declared)
    se = stderr if math.isfinite(stderr) else 0.0
    return gap > DECLARED_Z * se and gap > DECLARED_REL * abs(declared)

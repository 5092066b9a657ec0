"""Physical parameters of the geared DC motor and its load.

All values refer to the **output shaft** (after the 30:1 gearbox), as the paper
measures load speed against input voltage. Sources of defaults are given per
field; ``REFERENCE.md`` in the course's shared folder collects them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from labkit.errors import ParameterError

#: Units of each field, for tables and error messages.
UNITS = {
    "Ra": "ohm",
    "La": "H",
    "Ks": "V s/rad",
    "J": "kg m^2",
    "B": "N m s/rad",
    "Tc": "N m",
    "gear_ratio": "-",
    "counts_per_rev": "counts/rev",
    "v_supply": "V",
}


@dataclass(frozen=True)
class MotorParams:
    """Parameters of the paper's model, Eqs. (1)-(5), at the output shaft.

    Parameters
    ----------
    Ra : float
        Armature resistance  [ohm]. Default 7.10 ohm: SimTwo EMG30 scene
        (P33a/SimTwo, RobotFactoryLite/AGV_old.xml, ``ri``).
    La : float
        Armature inductance  [H]. Default 3.4 mH: same scene, ``li``.
    Ks : float
        Torque constant = back-EMF constant  [N m/A = V s/rad], output shaft,
        Eqs. (3)-(4). Default 0.510: same scene, ``ki``.
    J : float
        Total inertia at the output shaft (motor + gearbox + load)  [kg m^2],
        Eq. (5). Default 3.65e-4: public MATLAB fit of the EMG30 with a small
        wheel load (REFERENCE.md).
    B : float
        Viscous friction coefficient  [N m s/rad], Eq. (2). Default 9.32e-4:
        SimTwo scene, ``bv``.
    Tc : float
        Coulomb (dry) friction torque  [N m], Eq. (2); the shaft sticks while the
        driving torque is below it. Default 0.040: SimTwo scene, ``fc``.
    gear_ratio : float
        Gearbox reduction  [-]. Default 30: EMG30 datasheet.
    counts_per_rev : int
        Encoder counts per output-shaft revolution  [counts/rev]. Default 360:
        EMG30 datasheet.
    v_supply : float
        Supply voltage, the largest magnitude the driver can apply  [V].
        Default 12 V: EMG30 rated voltage (datasheet).
    """

    Ra: float = 7.10
    La: float = 3.4e-3
    Ks: float = 0.510
    J: float = 3.65e-4
    B: float = 9.32e-4
    Tc: float = 0.040
    gear_ratio: float = 30.0
    counts_per_rev: int = 360
    v_supply: float = 12.0

    def __post_init__(self) -> None:
        positive = ("Ra", "La", "Ks", "J", "gear_ratio", "counts_per_rev", "v_supply")
        non_negative = ("B", "Tc")
        for f in fields(self):
            value = getattr(self, f.name)
            unit = UNITS[f.name]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(
                    f"{f.name} must be a number in [{unit}], got {value!r}. "
                    f"Pass a float, e.g. {f.name}={f.default!r}."
                )
            if not math.isfinite(value):
                raise ParameterError(f"{f.name} must be finite [{unit}], got {value!r}.")
            if f.name in positive and value <= 0:
                hint = {
                    "J": " An inertia cannot be negative or zero: check the sign of J_estimated - J_load and the units (kg m^2, not g cm^2).",
                    "Ra": " A winding always has some resistance; the EMG30's is about 5-8 ohm.",
                    "La": " Use a small positive inductance (the EMG30's is about 3.4 mH = 3.4e-3 H).",
                }.get(f.name, "")
                raise ParameterError(f"{f.name} must be > 0 [{unit}], got {value!r}.{hint}")
            if f.name in non_negative and value < 0:
                raise ParameterError(
                    f"{f.name} must be >= 0 [{unit}], got {value!r}. Friction always opposes motion, "
                    "so its coefficient is not negative."
                )
        if self.counts_per_rev != int(self.counts_per_rev):
            raise ParameterError(
                f"counts_per_rev must be a whole number of counts, got {self.counts_per_rev!r}."
            )

    # --- derived quantities (for teaching and for initial guesses) ---
    @property
    def tau_electrical(self) -> float:
        """Electrical time constant La/Ra  [s]."""
        return self.La / self.Ra

    @property
    def tau_mechanical(self) -> float:
        """Mechanical time constant J Ra / (Ks^2 + B Ra)  [s] (from Eqs. 1-5 with La = 0)."""
        return self.J * self.Ra / (self.Ks**2 + self.B * self.Ra)

    @property
    def static_gain(self) -> float:
        """Slope of steady-state speed vs voltage above the friction threshold  [(rad/s)/V]."""
        return self.Ks / (self.Ks**2 + self.B * self.Ra)

    def steady_speed(self, voltage: float) -> float:
        """Steady-state output speed at a constant voltage  [rad/s].

        From Eqs. (1)-(5) with d/dt = 0: ``omega = (Ks U - Tc Ra) / (Ks^2 + B Ra)``
        for ``Ks |U| / Ra > Tc``, zero otherwise (the shaft sticks).
        """
        v = max(-self.v_supply, min(self.v_supply, float(voltage)))
        drive = self.Ks * abs(v) / self.Ra
        if drive <= self.Tc:
            return 0.0
        w = (self.Ks * abs(v) - self.Tc * self.Ra) / (self.Ks**2 + self.B * self.Ra)
        return math.copysign(w, v)

    def replace(self, **changes) -> "MotorParams":
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - set(UNITS)
        if unknown:
            raise ParameterError(
                f"unknown motor parameter(s) {sorted(unknown)!r}; known: {sorted(UNITS)!r}."
            )
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return asdict(self)


#: The EMG30 with a small wheel load, defaults as documented on :class:`MotorParams`.
EMG30 = MotorParams()


def lab_motor(J_load: float | None = None) -> MotorParams:
    """The EMG30 driving the control-lab load (vinyl record + two plates).

    Parameters
    ----------
    J_load : float, optional
        Load inertia  [kg m^2]. Default: :func:`labkit.motor.inertia.paper_load` (the
        course's illustrative record-and-plates load, which gives a time
        constant of about 150 ms as the paper reports).
    """
    from labkit.motor.inertia import paper_load

    if J_load is None:
        J_load = paper_load().J
    if J_load < 0:
        raise ParameterError(f"J_load must be >= 0 [kg m^2], got {J_load!r}.")
    return EMG30.replace(J=EMG30.J + J_load)


#: Where each EMG30 default comes from (REFERENCE.md in the course's shared folder).
SOURCES = {
    "Ra": "SimTwo EMG30 scene (P33a/SimTwo RobotFactoryLite/AGV_old.xml, ri); datasheet 12 V / 2.5 A stall gives 4.8 ohm",
    "La": "SimTwo EMG30 scene (li); the paper measured it directly",
    "Ks": "SimTwo EMG30 scene (ki, output shaft); datasheet no-load point gives about 0.50",
    "J": "MATLAB fit of the EMG30 with a small wheel load (REFERENCE.md)",
    "B": "SimTwo EMG30 scene (bv)",
    "Tc": "SimTwo EMG30 scene (fc); another public fit gives 0.0746",
    "gear_ratio": "EMG30 datasheet (30:1)",
    "counts_per_rev": "EMG30 datasheet (360 counts per output turn)",
    "v_supply": "EMG30 datasheet (rated voltage 12 V)",
}

DESCRIPTIONS = {
    "Ra": "armature resistance, Eq. (1)",
    "La": "armature inductance, Eq. (1)",
    "Ks": "torque / back-EMF constant, Eqs. (3)-(4)",
    "J": "inertia at the output shaft, Eq. (5)",
    "B": "viscous friction, Eq. (2)",
    "Tc": "Coulomb friction torque, Eq. (2)",
    "gear_ratio": "gearbox reduction",
    "counts_per_rev": "encoder counts per output revolution",
    "v_supply": "supply voltage (largest |U_a|)",
}


def parameter_table(params: MotorParams = EMG30):
    """The parameters with units, meaning and source, as a pandas DataFrame."""
    import pandas as pd

    rows = []
    for name, value in params.as_dict().items():
        rows.append({"parameter": name, "value": value, "unit": UNITS[name],
                     "meaning": DESCRIPTIONS[name], "source": SOURCES[name]})
    return pd.DataFrame(rows).set_index("parameter")

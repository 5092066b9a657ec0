"""Moments of inertia of the lab load (paper, Sect. 2).

The paper's load is a vinyl record plus two flat rectangular plates mounted off
the axis. Each part's inertia about the shaft axis is computed here; the
parallel-axis theorem moves a plate's inertia from its own centre to the shaft.
All inputs in SI units: masses [kg], lengths [m], results [kg m^2].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from labkit.errors import ParameterError


def _check(name: str, value: float, unit: str, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f"{name} must be a finite number in [{unit}], got {value!r}.")
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ParameterError(
            f"{name} must be {bound} [{unit}], got {value!r}. Masses and lengths are positive; "
            "check the sign and the units (kg and m, not g and cm)."
        )
    return float(value)


def disc(m: float, r: float) -> float:
    """Solid disc about its axis: ``J_d = 1/2 m_d r_d^2`` (paper, Sect. 2).

    Parameters
    ----------
    m : mass  [kg]
    r : radius  [m]

    Returns
    -------
    J  [kg m^2]
    """
    m = _check("m (disc mass)", m, "kg")
    r = _check("r (disc radius)", r, "m")
    return 0.5 * m * r**2


def plate(m: float, a: float, b: float) -> float:
    """Flat rectangular plate about the axis through its centre, normal to it:
    ``J_r = m (a^2 + b^2) / 12`` (paper, Sect. 2).

    Parameters
    ----------
    m : mass  [kg]
    a, b : side lengths  [m]
    """
    m = _check("m (plate mass)", m, "kg")
    a = _check("a (plate side)", a, "m")
    b = _check("b (plate side)", b, "m")
    return m * (a**2 + b**2) / 12.0


def parallel_axis(J_centre: float, m: float, r_p: float) -> float:
    """Parallel-axis theorem: ``J = J_centre + m r_p^2`` (paper, Sect. 2).

    Parameters
    ----------
    J_centre : inertia about the part's own centre of mass  [kg m^2]
    m : mass of the part  [kg]
    r_p : distance between the shaft axis and the part's centre of mass  [m]
    """
    J_centre = _check("J_centre", J_centre, "kg m^2", allow_zero=True)
    m = _check("m", m, "kg")
    r_p = _check("r_p (axis offset)", r_p, "m", allow_zero=True)
    return J_centre + m * r_p**2


@dataclass(frozen=True)
class Part:
    """One part of a load: its name and its inertia about the shaft axis  [kg m^2]."""

    name: str
    J: float
    spec: tuple = ()


@dataclass
class Load:
    """A load made of parts; ``J`` is their sum about the shaft axis  [kg m^2]."""

    parts: list[Part] = field(default_factory=list)

    def add_disc(self, name: str, m: float, r: float) -> "Load":
        self.parts.append(Part(name, disc(m, r), (("kind", "disc"), ("name", name), ("m", m), ("r", r))))
        return self

    def add_plate(self, name: str, m: float, a: float, b: float, r_p: float = 0.0) -> "Load":
        """A plate whose centre sits ``r_p`` [m] from the shaft axis."""
        spec = (("kind", "plate"), ("name", name), ("m", m), ("a", a), ("b", b), ("r_p", r_p))
        self.parts.append(Part(name, parallel_axis(plate(m, a, b), m, r_p), spec))
        return self

    @property
    def J(self) -> float:
        return sum(p.J for p in self.parts)

    def to_dict(self) -> dict:
        """The measurements (not just the inertias), to save and to recompute from."""
        return {"parts": [dict(p.spec) for p in self.parts if p.spec]}

    @classmethod
    def from_dict(cls, doc: dict) -> "Load":
        """Rebuild a load from :meth:`to_dict` output: parts of ``kind`` ``disc`` (m, r)
        or ``plate`` (m, a, b, r_p)."""
        if not isinstance(doc, dict) or not isinstance(doc.get("parts"), list):
            raise ParameterError(f"a load must be {{'parts': [...]}}, got {doc!r:.120}.")
        load = cls()
        for k, part in enumerate(doc["parts"]):
            if not isinstance(part, dict):
                raise ParameterError(f"load part {k} must be a dict, got {part!r}.")
            kind = part.get("kind")
            name = str(part.get("name", f"part {k + 1}"))
            need = {"disc": ("m", "r"), "plate": ("m", "a", "b")}.get(kind)
            if need is None:
                raise ParameterError(f"load part {k} ({name!r}) has kind {kind!r}; use 'disc' or 'plate'.")
            missing = [x for x in need if x not in part]
            if missing:
                raise ParameterError(f"load part {k} ({name!r}) lacks {missing!r}; a {kind} needs {list(need)!r}.")
            if kind == "disc":
                load.add_disc(name, part["m"], part["r"])
            else:
                load.add_plate(name, part["m"], part["a"], part["b"], part.get("r_p", 0.0))
        return load

    def table(self):
        """The parts and their inertias as a pandas DataFrame (plus a total row)."""
        import pandas as pd

        rows = [{"part": p.name, "J [kg m^2]": p.J} for p in self.parts]
        rows.append({"part": "total J_load", "J [kg m^2]": self.J})
        return pd.DataFrame(rows)


def paper_load() -> Load:
    """The course's record-and-plates load.

    The paper gives the shapes but not the masses and sizes. These are
    illustrative: a 12-inch LP (r = 0.15 m, m = 0.14 kg; REFERENCE.md gives
    0.15 m and 0.12-0.18 kg) and two 0.15 kg plates of 0.10 m x 0.05 m whose
    centres sit 0.11 m from the axis. With the EMG30 defaults this gives a
    mechanical time constant of about 150 ms, as the paper reports (Sect. 3).
    """
    return (
        Load()
        .add_disc("vinyl record", m=0.14, r=0.15)
        .add_plate("plate 1", m=0.15, a=0.10, b=0.05, r_p=0.11)
        .add_plate("plate 2", m=0.15, a=0.10, b=0.05, r_p=0.11)
    )


def motor_inertia(J_estimated: float, J_load: float) -> float:
    """Motor (rotor + gearbox) inertia at the output shaft: ``J_m = J - J_L`` (paper, Sect. 2).

    Parameters
    ----------
    J_estimated : total inertia identified from a step test  [kg m^2]
    J_load : load inertia computed from its parts  [kg m^2]

    Raises
    ------
    ParameterError
        When ``J_load`` exceeds ``J_estimated``: a motor cannot have negative
        inertia, so either the estimate or the load measurements are wrong.
    """
    J_estimated = _check("J_estimated", J_estimated, "kg m^2")
    J_load = _check("J_load", J_load, "kg m^2", allow_zero=True)
    J_m = J_estimated - J_load
    if J_m <= 0:
        raise ParameterError(
            f"J_motor = J_estimated - J_load = {J_estimated!r} - {J_load!r} = {J_m!r} kg m^2 is not positive. "
            "The load alone cannot have more inertia than motor and load together: re-check the load's "
            "masses and sizes (kg and m? radius, not diameter?) and the step-test estimate of J."
        )
    return J_m


def estimate_inertia(tau: float, Ra: float, Ks: float, B: float) -> float:
    """Total inertia [kg m^2] from a measured mechanical time constant ``tau`` [s].

    Inverts ``tau = J Ra / (Ks^2 + B Ra)`` (Eqs. 1-5 with the inductance neglected,
    ``La/Ra`` being about 0.5 ms against ``tau`` of about 150 ms):
    ``J = tau (Ks^2 + B Ra) / Ra``. ``Ra`` [ohm], ``Ks`` [V s/rad], ``B`` [N m s/rad].
    """
    tau = _check("tau (time constant)", tau, "s")
    Ra = _check("Ra", Ra, "ohm")
    Ks = _check("Ks", Ks, "V s/rad")
    B = _check("B", B, "N m s/rad", allow_zero=True)
    return tau * (Ks**2 + B * Ra) / Ra

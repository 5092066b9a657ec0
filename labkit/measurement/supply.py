"""The supply voltage a measurement file declares (``# supply_voltage: 12.6``), for the supply-sag effect.

The bridge's source voltage with no current [V] (a battery's open-circuit voltage, a bench supply's
setting). It is the ``V_s`` of :class:`labkit.motor.effects.driver.SupplySag` (``u_eff = d (V_s - R_s i_s)``,
duty ``d = u / V_s``). A file without the line leaves it to ``# v_supply:``.
"""

from __future__ import annotations

import math

from labkit.errors import DataFileError

#: the header key (``# supply_voltage: 12.6``, normalised as labkit.measurement.files reads keys)
KEY = "supply_voltage"


def supply_voltage(attrs: dict, source: str = "data") -> float | None:
    """The file's ``# supply_voltage:`` [V] from its metadata ``attrs``, or ``None`` when it has none.

    Raises
    ------
    DataFileError
        The value is not a positive number of volts below 1000 V.
    """
    if KEY not in attrs:
        return None
    v = attrs[KEY]
    ok = not isinstance(v, (bool, str)) and isinstance(v, (int, float)) and math.isfinite(float(v)) \
        and 0.0 < float(v) < 1000.0
    if not ok:
        raise DataFileError(f"{source}: metadata 'supply_voltage' must be the source's voltage in volts, a "
                            f"positive number, got {v!r}. Write e.g. '# supply_voltage: 12.6'.")
    return float(v)

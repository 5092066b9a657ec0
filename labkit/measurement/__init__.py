"""Layer 3, measurement: what a run recorded, as labkit reads it.
Loading and checking measurement files (``files``), the measurement as arrays (``data``: ``Data``,
``TorqueData``), the speed sensors (``sensors``: counts per sample, derived, measured), the declared
motor (``motorfile``: ``# Ra:`` lines, ``--motor FILE.json``), the declared supply (``supply``:
``# supply_voltage:``) and the paper's two tests run on a model (``experiments``). Nothing here fits or judges a model.
May import: the ground floor, labkit.motor and labkit.control."""

"""Layer 6, hardware: the one Motor interface, the in-process simulated motor, the serial driver, port discovery, the recorder, the simulated Arduino.
How a run reaches a motor (real or simulated) and how its samples reach disk, with 0 V on every exit path.
May import: the ground floor, labkit.motor, labkit.control and the three identification layers (labkit.measurement, labkit.fitting, labkit.discovery)."""

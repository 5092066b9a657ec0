"""Layer 4, fitting: a model's parameters from a measurement, and how well it then explains it.
The simulator for fits (``simulator``), the output-error fit (``output_error``: ``fit_model``,
``FitResult``), one effect added and refitted (``add_effect``), the inverse-dynamics fits of a
voltage-input run (``inverse_dynamics``) and of a torque-input run (``torque_input``), the FOPDT
step-test model (``fopdt``, Eq. 6), residuals (``residuals``: RMSE, fit %, correlations, plots) and a frequency response from a sweep or a chirp (``lockin``).
Nothing here decides which effect is missing.
May import: the ground floor, labkit.motor, labkit.control and labkit.measurement."""

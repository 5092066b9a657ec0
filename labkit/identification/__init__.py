"""Layer 3, experiments and identification: the paper's tests, FOPDT (Eq. 6), measurement files, grey-box fits, residuals, diagnosis, mystery data.
What a measurement says about the motor that made it.
May import: the ground floor, labkit.motor and labkit.control."""

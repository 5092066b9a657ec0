"""Layer 7, lessons: the widgets and check cells the notebooks use.
What a student sees and touches in JupyterLab; the physics comes from the layers below.
May import: every layer below (motor, control, measurement, fitting, discovery, hardware) and the ground floor."""

"""Layer 5, discovery: which physical effect the model is missing.
The search over effect sets (``search``: ``diagnose``), the verdict rule (``rule``), the fitters it
uses (``fitters``), its result and words (``diagnosis``), one name for one model and equivalent
explanations (``names``), the input that separates two explanations (``separate``), mystery
data with a hidden effect (``mystery``) and with physics outside the catalogue (``outside``).
May import: the ground floor, labkit.motor, labkit.control, labkit.measurement and labkit.fitting."""

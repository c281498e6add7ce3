from noisefit.validation import as_generator  # noqa: F401  (simulate.py still imports it from here)

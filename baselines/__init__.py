"""Controllers, estimators and evaluation tools for the eha-gym environments."""

"""LightningModules and DataModules, and the one way both models are fitted (:func:`fit`)."""

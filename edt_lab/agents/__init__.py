"""Trained agents as data: the bundle (model zip + model config + normalisation), loading, shipping."""

"""System identification: a roll model (model file) from a recorded flight (``python -m tools identify``)."""

"""The built-in aircraft models as model files (``<name>.toml``, see :mod:`protocol.modelfile`)."""

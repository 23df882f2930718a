"""The version of ehss: one definition, read by the public API and by the metadata that
``ehss run`` writes (a base module: no ehss imports)."""

__all__ = ["__version__"]

__version__ = "0.1.0"

"""DexSynRefine: from a handful of human hand-object demonstrations to physically grounded dexterous robot actions."""

__version__ = "0.1.0"

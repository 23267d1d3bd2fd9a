"""r4dyn: radar-aided self-supervised monocular depth (R4Dyn, 3DV 2021)."""

__version__ = "0.1.0"

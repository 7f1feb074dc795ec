"""Readers (and writers) of measured BRDF files: MERL, RGL-EPFL, Cornell ASTM."""

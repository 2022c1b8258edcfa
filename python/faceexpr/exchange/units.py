"""Units at the file boundary.

faceexpr works in millimetres; glTF is defined in metres. This is the one conversion factor:
writers multiply by it, readers divide by it.
"""

__all__ = ["MM_TO_M"]

#: Millimetres -> metres (glTF positions).
MM_TO_M = 1e-3

"""Type stubs for the native module ``faceexpr._core`` (checked with ``mypy.stubtest``)."""

import numpy as np
import numpy.typing as npt

__version__: str

class FormatError(ValueError): ...

# --- formats ---

# --- geometry ---

# --- morph ---

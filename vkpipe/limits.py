"""Numeric limits shared by the scene loader and the shape definitions.

Plain constants, importing nothing of vkpipe, so that both ``vkpipe.scene`` and
``vkpipe.shapes`` can read them without an import cycle.
"""

# Every number is at most this in magnitude: the renderer works in float32, where
# squared lengths of larger values (vertex positions under scale) overflow.
MAX_MAGNITUDE = 1e9
# Surface sizes and |scale| components: within [MIN_SIZE, MAX_SIZE], so that the
# products of derivatives behind a normal stay normal float32 numbers.
MIN_SIZE, MAX_SIZE = 1e-6, 1e6
MAX_FLAG_K = 1000.0          # the auto rule samples 32 points per wave of a flag

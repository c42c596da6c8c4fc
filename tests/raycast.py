"""Compatibility shim: the reference ray caster now lives in vkpipe.reference
(vkpipe/reference/raycast.py and geometry.py); tests import it as `raycast`."""
from vkpipe.reference.geometry import *  # noqa: F401,F403
from vkpipe.reference.geometry import piece_roots  # noqa: F401
from vkpipe.reference.raycast import *  # noqa: F401,F403
from vkpipe.reference.raycast import _depth_range  # noqa: F401

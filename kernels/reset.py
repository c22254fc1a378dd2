"""Kernels run once per :meth:`~warpgait.engine.Engine.reset`, apart from the step kernels: a Warp module compiles
(and is cached) as a whole, so the engine's first GPU run with the block schedule compiles only these small
kernels and the block kernel, never the one-thread-per-world step kernels of :mod:`.step` (an RK4 step with the
controller inlined: minutes of NVRTC and ptxas for sm_90)."""

import warp as wp

from .articulation import kinematics
from .simbicon import com_state
from .types import MODULE_OPTIONS, ControllerState, ModelArrays, Scratch, StateArrays, real, vec3

wp.set_module_options(MODULE_OPTIONS)  # fast math when WARPGAIT_FAST_MATH is set (kernels.types)


@wp.kernel(enable_backward=False)
def controller_init_kernel(m: ModelArrays, st: StateArrays, scr: Scratch, cs: ControllerState):
    """Initial COM of each world (``cs.com``; its height ``cs.com0_y`` is the fall criterion's reference), at the
    state just set; the airborne time starts at zero."""
    w = wp.tid()
    kinematics(w, m, st, scr)
    c6 = com_state(w, m, st, scr, False)
    cs.com0_y[w] = c6[1]
    cs.airborne[w] = real(0.0)
    cs.com[w] = vec3(c6[0], c6[1], c6[2])

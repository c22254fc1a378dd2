"""Host cost of one kernel launch of the engine's step kernel, as ``Engine.simulate`` issued it until 2026-12-20
(``wp.launch``, every struct argument packed again on each call) and as it does now (a launch recorded once with
``record_cmd=True`` and replayed, only the step count or frame number set): zero-step launches, so the kernel
does no work and the time is the launch's own. A simulation issues two launches per recorded frame.

    python bench/launch_overhead.py [--device cpu] [--worlds 12] [--launches 3000]
"""

import argparse
import sys
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--worlds", type=int, default=12)
    p.add_argument("--launches", type=int, default=3000)
    args = p.parse_args(argv)

    import warp as wp

    from warpgait import Engine, SimOptions, standard_human
    from warpgait.kernels import step as step_kernels
    from warpgait.walks import canonical_walk, walk_initial_state

    model = standard_human(1.75, 70.0)
    controller = canonical_walk()
    eng = Engine([model] * args.worlds, SimOptions(), controller=controller, device=args.device, schedule="world")
    eng.reset(*walk_initial_state(model, controller))
    eng.step(1)  # load the module

    def inputs():
        return eng._args() + [eng.rk4] + eng._ctrl_args() + [0]

    def per_launch(fn) -> float:
        wp.synchronize_device(eng.device)
        t = time.perf_counter()
        for _ in range(args.launches):
            fn()
        wp.synchronize_device(eng.device)
        return (time.perf_counter() - t) / args.launches * 1e6

    packed = per_launch(lambda: wp.launch(step_kernels.step_kernel, dim=eng.num_worlds, inputs=inputs(),
                                          device=eng.device, block_dim=eng.world_block_dim()))
    cmd = eng._step_launch(0)
    replayed = per_launch(lambda: (cmd.set_param_by_name("n_substeps", 0), cmd.launch()))
    print(f"step kernel, {args.worlds} worlds, device {args.device}, zero steps, {args.launches} launches each: "
          f"wp.launch {packed:.1f} us per launch, recorded launch replayed {replayed:.1f} us "
          f"({packed / replayed:.1f}x less host time per launch)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A scripted population sweep with the Python API: how does the tracking loss of the canonical walk grow as an
ankle weight on the right shank moves away from the one the target was walked with?

Every (model, controller, target) triple is one world of a single batched simulation; the loss of each is
computed on the device. Run: ``python -m warpgait.examples.population_sweep [--seconds 3] [--device cuda:0]``.
"""

import argparse

import numpy as np

from warpgait import standard_human
from warpgait.engine import Engine, SimOptions
from warpgait.loss import TERMS, Target
from warpgait.population import evaluate
from warpgait.walks import canonical_walk, walk_initial_state


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--device", default=None)
    args = p.parse_args(argv)
    options = SimOptions(dt=1 / 1200)
    model = standard_human(1.75, 70.0)
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller, options=options, device=args.device)

    # the target: the same walk with a 2.3 kg weight on the right shank
    truth = model.with_added_mass("shank_r", 2.3)
    eng = Engine(truth, options, controller=controller, device=args.device)
    eng.reset(q0, v0)
    target = Target.from_recording(eng.simulate(args.seconds, record_dt=1 / 24))

    weights = np.linspace(0.0, 4.0, 9)
    triples = [(model.with_added_mass("shank_r", kg) if kg > 0 else model, controller, target) for kg in weights]
    result = evaluate(triples, options, device=args.device, record=True)
    print(f"{'weight kg':>9} {'loss':>8}  " + " ".join(f"{t:>7}" for t in TERMS))
    for kg, loss, terms in zip(weights, result.loss, result.terms):
        print(f"{kg:9.2f} {loss:8.3f}  " + " ".join(f"{v:7.3f}" for v in terms))
    best = weights[int(np.argmin(result.loss))]
    print(f"lowest loss at {best:.2f} kg (the target's: 2.30 kg); recorded {result.recording.num_worlds} worlds × "
          f"{result.recording.num_frames} frames")
    return result


if __name__ == "__main__":
    main()

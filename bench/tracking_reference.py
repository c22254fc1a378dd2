"""How far each of the pipeline's joint-angle estimates is from the truth, on the synthetic round trip (the
canonical walk of the standard model, 8 s → synthetic Kinect → clean → calibrate → personal model): RMS [rad] of
the hips' geodesic angle and the knees' and ankles' angle differences against the generating walk, per estimate
(segment-wise or whole-skeleton IK, with or without the noise-adaptive filter, fixed low-pass at 2 / 4 / 6 Hz or
none), noise-free and with 1.5 cm noise. The conversion's tracking reference (``warpgait.convert.TRACKING_REFERENCE``)
is chosen from this table.

    python bench/tracking_reference.py [--seed 11] [--out bench/results/tracking_reference.txt]
"""

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--out")
    args = p.parse_args(argv)

    from warpgait import Engine, SimOptions, standard_human
    from warpgait.capture.calibrate import calibrate
    from warpgait.capture.clean import clean
    from warpgait.capture.motion import capture_qpos
    from warpgait.capture.personal import personal_model
    from warpgait.capture.synthetic import synthetic_kinect
    from warpgait.capture.agreement import joint_angle_error
    from warpgait.walks import canonical_walk, walk_initial_state

    model = standard_human(1.75, 70.0)
    controller = canonical_walk()
    eng = Engine(model, SimOptions(), controller=controller)
    eng.reset(*walk_initial_state(model, controller))
    rec = eng.simulate(8.0, record_dt=1 / 120)
    qs = model.q_starts()
    estimates = (("segments, 2 Hz (the calibration's aim)", dict(cutoff=2.0, ik=False, denoise=False)),
                 ("segments, 6 Hz", dict(cutoff=6.0, ik=False, denoise=False)),
                 ("segments, no low-pass", dict(cutoff=None, ik=False, denoise=False)),
                 ("IK + filter, 2 Hz (captured.usda)", dict(cutoff=2.0, ik=True, denoise=True)),
                 ("IK + filter, 6 Hz", dict(cutoff=6.0, ik=True, denoise=True)),
                 ("IK + filter, no low-pass (tracking reference)", dict(cutoff=None, ik=True, denoise=True)))
    lines = [f"synthetic round trip, canonical walk 8 s, seed {args.seed}; RMS [rad] against the truth, frames 30 "
             "to −30 (away from the filters' ends)", "",
             "| noise | estimate | hips | knees | ankles |", "|---|---|---:|---:|---:|"]
    for noise in (0.0, 0.015):
        cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=noise, seed=args.seed)
        calibrated, _ = calibrate(clean(cap), 1.75)
        personal, _ = personal_model(calibrated, 1.75, 70.0)
        frames = np.clip(np.searchsorted(rec.time[0], calibrated.time - 1e-9), 0, rec.num_frames - 1)
        for label, kw in estimates:
            q = capture_qpos(calibrated, personal, **kw)
            group = {}
            for j in ("hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r"):
                i = model.joint_index(j)
                sl = slice(qs[i], qs[i] + model.bodies[i].joint.nq)
                err = joint_angle_error(model.bodies[i].joint, rec.qpos[0][frames][30:-30, sl], q[30:-30, sl])
                group.setdefault(j.split("_")[0], []).append(err)
            rms = [float(np.sqrt(np.mean(np.concatenate(group[g]) ** 2))) for g in ("hip", "knee", "ankle")]
            lines.append(f"| {100 * noise:.1f} cm | {label} | " + " | ".join(f"{v:.3f}" for v in rms) + " |")
            print(lines[-1], flush=True)
    if args.out:
        from warpgait.runfolder import atomic_write_text

        atomic_write_text(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

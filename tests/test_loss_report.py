"""The report's loss preset (§3.6.3, Table 1): every term against an independent numpy implementation (both readings
of its sums, both target-COM choices), hand-computed values, the eq. 13 fall rule, and the TOML preset."""

import numpy as np
import pytest
from conftest import heading_frame, reference_integral

from warpgait.errors import OptionError
from warpgait.loss import (REPORT_SCALE, REPORT_TERMS, REPORT_THRESHOLD, REPORT_WEIGHT, TERMS, LossConfig, Target,
                           body_com_trajectory)

RD = 1 / 24
DT = 1 / 1200




@pytest.fixture(scope="module")
def two_worlds(walk):
    """The standard model and +2.3 kg on shank_r walked 2 s from the same state: (engine, device frames, host)."""
    from warpgait.engine import Engine, SimOptions

    model, c, q0, v0 = walk
    eng = Engine([model, model.with_added_mass("shank_r", 2.3)], SimOptions(dt=DT), controller=c)
    eng.reset(q0, v0)
    dev = eng.simulate_on_device(2.0, RD)
    return eng, dev, eng.to_recording(dev, RD)


def _R(q):
    from warpgait.model import quat_to_matrix

    return np.array([quat_to_matrix(x) for x in q.reshape(-1, 4)]).reshape(q.shape[:-1] + (3, 3))


def _rel_rotvec(qa, qb):
    """rotvec of conj(qa) ⊗ qb, batched."""
    from scipy.spatial.transform import Rotation

    ra = Rotation.from_quat(np.roll(qa.reshape(-1, 4), -1, axis=-1))
    rb = Rotation.from_quat(np.roll(qb.reshape(-1, 4), -1, axis=-1))
    return (ra.inv() * rb).as_rotvec().reshape(qa.shape[:-1] + (3,))


def report_reference(model, rec, w, tgt: Target, cfg: LossConfig, candidate=None):
    """The report's nine ‖E_m(t)‖ and the loss, in numpy/scipy, for world ``w`` of a host recording whose
    world ``w`` simulated ``candidate`` (default ``model``, the start model)."""
    candidate = candidate or model
    F = tgt.num_frames
    par = model.parent_indices
    B = len(model.bodies)
    P, Q = rec.body_pos[w, :F], rec.body_quat[w, :F]
    Pt, Qt = tgt.body_pos, tgt.body_quat
    f1 = np.minimum(np.arange(F) + 1, F - 1)
    f0 = f1 - 1
    agg = (lambda d: np.linalg.norm(d, axis=-1).sum(-1)) if cfg.sum_norms else \
        (lambda d: np.linalg.norm(d.sum(-2), axis=-1))
    ct = body_com_trajectory(model if cfg.target_com == "start" else candidate, Pt, Qt)
    cs = rec.com_pos[w, :F]
    E = np.zeros((F, len(TERMS)))
    E[:, 0] = np.linalg.norm(cs - ct, axis=-1)
    E[:, 1] = np.linalg.norm((cs[f1] - cs[f0]) - (ct[f1] - ct[f0]), axis=-1) / RD

    def heading(q):
        R = _R(q)
        return np.arctan2(R[..., 0, 2], R[..., 2, 2])

    hs, ht = heading(Q[:, 0]), heading(Qt[:, 0])
    E[:, 2] = np.abs((hs - ht + np.pi) % (2 * np.pi) - np.pi)

    joints = np.arange(1, B)
    E[:, 3] = agg(heading_frame(P, hs, joints) - heading_frame(Pt, ht, joints)) / B
    def joint_quat(Qa):
        from scipy.spatial.transform import Rotation

        qp = Rotation.from_quat(np.roll(Qa[:, par[1:]].reshape(-1, 4), -1, -1))
        qc = Rotation.from_quat(np.roll(Qa[:, 1:].reshape(-1, 4), -1, -1))
        return np.roll((qp.inv() * qc).as_quat().reshape(F, B - 1, 4), 1, -1)

    js, jt = joint_quat(Q), joint_quat(Qt)
    ws = _rel_rotvec(js[f0], js[f1]) / RD
    wt = _rel_rotvec(jt[f0], jt[f1]) / RD
    E[:, 4] = agg(ws - wt) / (B - 1)
    end = [model.index(b) for b in cfg.end_bodies]
    E[:, 5] = agg(heading_frame(P, hs, end) - heading_frame(Pt, ht, end))
    # joint torques in world axes from the generalized forces
    Rw = _R(Q)
    vs = model.v_starts()
    tau = rec.tau[w, :F]
    torques = np.zeros((F, B - 1, 3))
    for k, i in enumerate(joints):
        j = model.bodies[i].joint
        if j.type == "ball":
            torques[:, k] = np.einsum("fij,fj->fi", Rw[:, i], tau[:, vs[i]:vs[i] + 3])
        elif j.type == "hinge":
            torques[:, k] = (Rw[:, i] @ np.asarray(j.axes[0])) * tau[:, vs[i], None]
        else:
            Rjp = _R(np.asarray(j.quat_parent)[None])[0]
            torques[:, k] = (Rw[:, par[i]] @ Rjp @ np.asarray(j.axes[0])) * tau[:, vs[i], None] \
                + (Rw[:, i] @ np.asarray(j.axes[1])) * tau[:, vs[i] + 1, None]
    E[:, 6] = agg(torques) / (candidate.total_mass * (B - 1))
    cb = np.concatenate([[i] * len(b.contact_points) for i, b in enumerate(model.bodies)]).astype(int)
    depth, cp = rec.contact_depth[w, :F], rec.contact_pos[w, :F]
    slide = np.zeros((F, 2, 3))
    touching = np.zeros(F, int)
    for k, foot in enumerate((model.index("foot_l"), model.index("foot_r"))):
        pts = cb == foot
        on = (depth[:, pts] > 0).any(-1)
        both = (depth[f0][:, pts] > 0) & (depth[f1][:, pts] > 0)
        disp = (cp[f1][:, pts] - cp[f0][:, pts]) * both[..., None]
        n = both.sum(-1)
        v = np.where(n[:, None] > 0, disp.sum(1) / np.maximum(n, 1)[:, None] / RD, 0.0)
        slide[:, k] = v * on[:, None]
        touching += on
    E[:, 7] = agg(slide)
    E[:, 8] = (touching == 0).astype(float)
    return (*reference_integral(E, cfg, RD), E)


def _device_loss(eng, dev, targets, cfg, **kw):
    from warpgait.loss import DeviceLoss

    return DeviceLoss(eng, targets, cfg, RD, **kw)(dev)


@pytest.mark.parametrize("reading", [{}, {"sum_norms": True}])
def test_report_terms_match_numpy_reference(walk, two_worlds, reading):
    model, *_ = walk
    eng, dev, rec = two_worlds
    tgt = Target.from_recording(rec, 0)  # world 1 (+2.3 kg shank) against world 0's walk
    cfg = LossConfig.report(**reading)
    total, terms, fell = _device_loss(eng, dev, [tgt, tgt], cfg, reference_model=model)
    assert not fell.any()
    for w, cand in enumerate((model, model.with_added_mass("shank_r", 2.3))):
        ref, _, _ = report_reference(model, rec, w, tgt, cfg, cand)
        np.testing.assert_allclose(terms[w], ref, rtol=1e-8, atol=1e-10)
    # world 0 is its own target: every tracking term is zero; effort and slide have no target
    for name in ("pos", "vel", "head", "local", "angvel", "end"):
        assert terms[0, TERMS.index(name)] == 0.0, name
    assert terms[1, TERMS.index("angvel")] > 1.0 and terms[1, TERMS.index("end")] > 1.0


def test_report_target_com_with_candidate_masses(walk, two_worlds):
    model, *_ = walk
    eng, dev, rec = two_worlds
    tgt = Target.from_recording(rec, 0)
    cfg = LossConfig.report(target_com="candidate")
    _, terms, _ = _device_loss(eng, dev, [tgt, tgt], cfg, reference_model=model)
    ref, _, _ = report_reference(model, rec, 1, tgt, cfg, model.with_added_mass("shank_r", 2.3))
    np.testing.assert_allclose(terms[1], ref, rtol=1e-8, atol=1e-10)
    # the target COM moves with the candidate's masses: pos differs from the start-model reading
    _, terms_start, _ = _device_loss(eng, dev, [tgt, tgt], LossConfig.report(), reference_model=model)
    assert terms[1, 0] != pytest.approx(terms_start[1, 0], rel=1e-3)


def test_report_hand_computed_values(walk, two_worlds):
    """A target shifted 0.1 m sideways: pos is exactly W·{T(1 − e^(−2·0.1))}_H; the COM velocity, heading and
    every character-frame term stay zero; a target turned by 0.2 rad about the pelvis gives head = W·{T(1 −
    e^(−1.5·0.2))}_H."""
    model, *_ = walk
    eng, dev, rec = two_worlds
    tgt = Target.from_recording(rec, 0)
    shifted = Target(tgt.time, tgt.body_pos + np.array([0.1, 0.0, 0.0]), tgt.body_quat, tgt.stance, tgt.qpos0,
                     tgt.qvel0)
    from warpgait.loss import _quat_mul_left
    a = 0.2
    qy = np.array([np.cos(a / 2), 0.0, np.sin(a / 2), 0.0])
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    root = tgt.body_pos[:, :1]
    turned = Target(tgt.time, (tgt.body_pos - root) @ Ry.T + root, _quat_mul_left(qy, tgt.body_quat), tgt.stance,
                    tgt.qpos0, tgt.qvel0)
    cfg = LossConfig.report()
    terms = np.array([_device_loss(eng, dev, [t, t], cfg, reference_model=model)[1][0] for t in (shifted, turned)])
    T = tgt.duration  # world 0 is the target's own walk
    assert terms[0, 0] == pytest.approx(10 * (T * (1 - np.exp(-2 * 0.1)) - 0.1), rel=1e-9)
    assert terms[1, 2] == pytest.approx(50 * (T * (1 - np.exp(-1.5 * a)) - 0.35), rel=1e-9)
    for k in (1, 2, 3, 4, 5):
        assert terms[0, k] < 1e-9, TERMS[k]
    for k in (3, 4, 5):  # character-frame terms are invariant to a turn about the pelvis
        assert terms[1, k] < 1e-9, TERMS[k]


def test_report_skip_and_fall(walk):
    """Lifted 1 m into the air the character touches nothing: skip = W·T(1 − e^(−40)); thrown down without a
    floor (COM below 0.1 × start), it has fallen: the fall loss, no terms."""
    from warpgait.engine import Engine, SimOptions
    from warpgait.standard import standing_qpos

    model, *_ = walk
    eng = Engine([model, model], SimOptions(dt=DT, gravity=(0, 0, 0)))
    q = np.array([standing_qpos(model)] * 2)
    q[0, 1] += 1.0
    eng.reset(q)
    eng.set_pd(1000.0, 100.0)
    dev = eng.simulate_on_device(0.5, RD)
    rec = eng.to_recording(dev, RD)
    tgt = Target.from_recording(rec, 0)
    total, terms, fell = _device_loss(eng, dev, [tgt, tgt], LossConfig.report(), reference_model=model)
    assert terms[0, TERMS.index("skip")] == pytest.approx(20 * tgt.duration * (1 - np.exp(-40)), rel=1e-9)
    assert not fell[0]
    # fall (eq. 13): without a floor, world 1 is thrown down at 3 m/s and its COM passes 0.1 × its start
    # height at t ≈ 0.27 s; world 0 is thrown up at 4 m/s and stays above it for the 0.5 s
    eng2 = Engine([model, model], SimOptions(dt=DT, ground=False))
    eng2.reset(np.array([standing_qpos(model)] * 2),
               np.array([[0.0, 4.0] + [0.0] * (model.nv - 2), [0.0, -3.0] + [0.0] * (model.nv - 2)]))
    eng2.set_pd(1000.0, 100.0)
    dev2 = eng2.simulate_on_device(0.5, RD)
    rec2 = eng2.to_recording(dev2, RD)
    h = rec2.com_pos[:, :, 1]
    assert h[1].min() < 0.1 * h[1, 0] and h[0].min() >= 0.1 * h[0, 0]
    tgt2 = Target.from_recording(rec2, 0)
    total2, terms2, fell2 = _device_loss(eng2, dev2, [tgt2, tgt2], LossConfig.report(), reference_model=model)
    assert fell2.tolist() == [False, True]
    cfg = LossConfig.report()
    worst = 100.0 + sum(cfg.weight[t] * max(tgt2.duration - cfg.threshold[t], 0.0) for t in REPORT_TERMS)
    assert cfg.fall_value(tgt2.duration) == pytest.approx(worst)  # above any loss of a walk that stays up
    assert cfg.fall_value(tgt2.duration, ground_forces=True) == pytest.approx(worst + 10.0 * tgt2.duration)
    assert total2[1] == pytest.approx(worst) and not terms2[1].any() and total2[0] < worst
    assert LossConfig.report(fall_loss=100.0).fall_value(4.0) == 100.0


def test_report_preset_from_toml_table():
    cfg = LossConfig.from_dict({"preset": "report", "pos": {"W": 3.0}, "sum_norms": True})
    assert cfg.preset == "report" and cfg.sum_norms and cfg.weight["pos"] == 3.0
    assert cfg.weight["vel"] == REPORT_WEIGHT["vel"] and cfg.threshold == REPORT_THRESHOLD or \
        cfg.threshold["head"] == REPORT_THRESHOLD["head"]
    assert cfg.scale == REPORT_SCALE and cfg.end_bodies == ("foot_l", "foot_r", "hand_l", "hand_r")
    assert LossConfig.from_dict(cfg.to_dict()) == cfg
    assert LossConfig.from_dict({}) == LossConfig() and LossConfig().preset == "report" and LossConfig().sum_norms
    assert LossConfig.from_dict({"preset": "warpgait"}).scale["pos"] == 10.0
    for bad, field in (({"preset": "x"}, "preset"), ({"preset": "report", "target_com": "y"}, "target_com"),
                       ({"sum_norms": 1}, "sum_norms")):
        with pytest.raises(OptionError, match=field):
            LossConfig.from_dict(bad)


def test_recorded_mean_contact_force_is_the_interval_impulse(walk):
    """Each recorded frame's mean contact force is the impulse of the steps since the previous frame / their time
    (exactly the box mean of the forces every step applied), and the feet's mean forces obey impulse–momentum:
    ∫ΣF dt − M g T = M Δv of the COM (vertical)."""
    from warpgait.engine import Engine, SimOptions

    model, c, q0, v0 = walk
    eng = Engine(model, SimOptions(dt=DT), controller=c)
    eng.reset(q0, v0)
    fine = eng.simulate(1.0, DT)
    eng.reset(q0, v0)
    coarse = eng.simulate(1.0, RD)
    n = round(RD / DT)
    ff = fine.foot_forces(mean=False)[0]
    fc = coarse.foot_forces()[0]
    box = np.stack([ff[n * (i - 1):n * i].mean(0) for i in range(1, fc.shape[0])])
    np.testing.assert_allclose(fc[1:], box, atol=1e-9 * np.abs(box).max())
    np.testing.assert_allclose(fc[0], coarse.foot_forces(mean=False)[0, 0], atol=1e-12)
    T = coarse.time[0, -1] - coarse.time[0, 0]
    impulse = fc[1:, :, 1].sum() * RD  # every step's force × dt, the interval means times their length
    M = model.total_mass
    dv = coarse.com_vel[0, -1, 1] - coarse.com_vel[0, 0, 1]
    assert impulse - M * 9.81 * T == pytest.approx(M * dv, abs=2e-3 * M * 9.81 * T)


def test_grf_term_hand_value(two_worlds, tmp_path):
    """The grf term, by hand: a target whose left-foot force is the simulation's own plus a constant 70 N
    (right foot: not measured) scores W·T·(1 − exp(−c·70 / (M g))) in world 0; a target without ground forces
    scores 0 and keeps the nine-term fall value; world 1 (+2.3 kg) differs from the start model's forces."""
    eng, dev, rec = two_worlds
    model = eng.model
    cfg = LossConfig()
    base = Target.from_recording(rec, 0, ground_forces=True)
    assert base.has_ground_forces and base.grf.shape == (base.num_frames, 2, 3)
    shifted = Target(**{**base.__dict__, "grf": base.grf.copy()})
    shifted.grf[:, 0] += np.array([0.0, 70.0, 0.0])
    shifted.grf[:, 1] = np.nan
    plain = Target.from_recording(rec, 0)
    total, terms, fell = _device_loss(eng, dev, [shifted, base], cfg, reference_model=model)
    k = TERMS.index("grf")
    E = 70.0 / (model.total_mass * 9.81)
    assert terms[0, k] == pytest.approx(cfg.weight["grf"] * base.duration * (1 - np.exp(-cfg.scale["grf"] * E)),
                                        rel=1e-9)
    assert terms[1, k] > 0.05  # the heavier world pushes harder on the ground than the start model did
    _, terms_plain, _ = _device_loss(eng, dev, [plain, plain], cfg, reference_model=model)
    assert not terms_plain[:, k].any()
    np.testing.assert_allclose(terms_plain[:, :k], terms[:, :k], rtol=1e-9, atol=1e-9)  # the nine report terms are untouched
    assert cfg.fall_value(4.0, ground_forces=True) == pytest.approx(cfg.fall_value(4.0) + cfg.weight["grf"] * 4.0)
    for t in (shifted, plain):  # the ground forces survive resampling, alignment and the NPZ round trip
        r = t.resampled(RD)
        assert (r.grf is None) == (t.grf is None)
    r = shifted.resampled(RD)
    np.testing.assert_allclose(r.grf[:, 0], shifted.grf[:, 0], atol=1e-6)
    assert np.isnan(r.grf[:, 1]).all()
    turned = shifted.body_pos[:, 0] @ np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]).T
    a = shifted.aligned_to(turned)  # a quarter turn about +Y: the forces turn with the bodies
    np.testing.assert_allclose(a.grf[:, 0], shifted.grf[:, 0] @ np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]).T,
                               atol=1e-6)
    back = Target.load_npz(shifted.save_npz(tmp_path / "t.npz"))
    np.testing.assert_array_equal(back.grf, shifted.grf)
    assert Target.load_npz(plain.save_npz(tmp_path / "p.npz")).grf is None


def test_simulated_plates_tell_the_heavier_body(walk):
    """Twin force plates (:func:`warpgait.twin.make_target`): the truth's ground reaction per foot with seeded
    noise; the grf term of the truth's own body is the noise floor, the start model's (2.3 kg lighter) is larger,
    and the vertical impulse carries the truth's weight."""
    from warpgait.engine import Engine
    from warpgait.identify import IdentifyConfig
    from warpgait.loss import DeviceLoss
    from warpgait.twin import make_target

    model, c, q0, v0 = walk
    cfg = IdentifyConfig(duration=1.5, dt=DT)
    truth = model.with_added_mass("trunk", 9.5)
    tgt = make_target(model, truth, c, q0, v0, cfg, 0.0, plates=True, plate_noise_n=10.0)
    again = make_target(model, truth, c, q0, v0, cfg, 0.0, plates=True, plate_noise_n=10.0)
    np.testing.assert_array_equal(tgt.grf, again.grf)  # seeded
    assert tgt.grf.shape == (tgt.num_frames, 2, 3) and np.isfinite(tgt.grf).all()
    vertical = tgt.grf[1:, :, 1].sum(1).mean()
    assert vertical == pytest.approx(truth.total_mass * 9.81, rel=0.06)
    eng = Engine([truth, model], cfg.sim_options(), controller=c)
    eng.reset(tgt.qpos0, tgt.qvel0)
    dl = DeviceLoss(eng, [tgt, tgt], cfg.loss, cfg.record_dt, reference_model=model)
    _, terms, fell = dl(eng.simulate_on_device(dl.seconds, cfg.record_dt))
    k = TERMS.index("grf")
    assert not fell.any() and terms[1, k] > 1.5 * terms[0, k] > 0


def test_reference_model_per_world_equals_each_world_scored_with_its_own(two_worlds):
    """A batch may hold worlds of several problems (lockstep fits): a reference model per world — the target's COM
    (report preset, ``target_com = "start"``) and the grf term's body weight — scores each world exactly as a batch
    whose every world has that world's reference."""
    eng, dev, rec = two_worlds
    light, heavy = eng.model, eng.model.with_added_mass("trunk", 9.5)
    base = Target.from_recording(rec, 0, ground_forces=True)
    shifted = Target(**{**base.__dict__, "grf": base.grf.copy()})
    shifted.grf[:, 0] += np.array([0.0, 70.0, 0.0])
    for cfg in (LossConfig.report(), LossConfig()):
        mixed = _device_loss(eng, dev, [shifted, shifted], cfg, reference_model=[light, heavy])
        alone = [_device_loss(eng, dev, [shifted, shifted], cfg, reference_model=ref) for ref in (light, heavy)]
        for w in range(2):
            for got, want in zip(mixed, alone[w]):
                np.testing.assert_array_equal(got[w], want[w])
        assert not np.array_equal(alone[0][1][1], alone[1][1][1])  # the reference changes world 1's terms
    with pytest.raises(OptionError, match="3 reference models for 2 worlds"):
        _device_loss(eng, dev, [shifted, shifted], LossConfig(), reference_model=[light, heavy, light])

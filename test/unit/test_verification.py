"""Verification on the dense clouds: the confidence, the success flag, adaptive effort, top-k.

The full held-out sets run in benchmarks/bench_verification.py (minutes); these tests take a
fixed subset of the same test split (never the calibration split the model was fitted on).
"""

import numpy as np
import pytest

from types import SimpleNamespace

from gpinet_ros.core.config import profile_config, with_overrides
from gpinet_ros.core.decision import (Attempt, Candidate, decide, decision_params, promote,
                                      should_doubt)
from gpinet_ros.core.degeneracy import slide_params, slide_test
from gpinet_ros.core.geometry import axis_angle_matrix, make_transform
from gpinet_ros.core.pipeline import Registrator
from gpinet_ros.core.verification import (fits_as_tightly, load_model, shipped_model,
                                          Verification, verify, verify_params)
from gpinet_ros.learning import verification_sets as sets
from shapes import DEGENERATE


@pytest.fixture(scope='module')
def kitti_features(outdoor, kitti_scans):
    scans, ref = kitti_scans
    return [outdoor.features(s) for s in scans], ref


def test_verify_interface_and_truth(outdoor, kitti_features):
    feats, ref = kitti_features
    v = verify(feats[1], feats[0], ref['1_to_0'], outdoor.verify_params)
    assert isinstance(v, Verification) and v.accepted and v.reason == ''
    assert 0.9 < v.confidence <= 1.0
    for key in ('overlap_src', 'overlap_tgt', 'rmse', 'normal_agreement',
                'free_space_violation', 'constraint', 'tight_share'):
        assert isinstance(v.measurements[key], float), key
    assert v.measurements['overlap_src'] > 0.8 and v.measurements['rmse'] < 0.5
    assert v.measurements['free_space_violation'] < 0.05


def test_a_lidar_scan_gets_the_free_space_test_from_its_sensor_model(outdoor, kitti_features):
    """A scan has a viewpoint: the test runs where the target sensor looked, at bins from its
    measured angular sampling, and a right pose leaves little beyond the self-violation."""
    feats, ref = kitti_features
    v = verify(feats[1], feats[0], ref['1_to_0'], outdoor.verify_params)
    assert feats[0].sensor.has_viewpoint and v.note == ''
    m = v.measurements
    assert m['free_space_tested'] == 1.0
    assert 0.0 <= m['free_space_excess'] <= m['free_space_violation'] < 0.05
    view = feats[0].__dict__['_free_space']
    (bin_deg,) = {w.bin_deg for w in view.values()}
    step = max(feats[0].sensor.azimuth_step_deg, feats[0].sensor.elevation_step_deg)
    finest = outdoor.config.acceptance.free_space_bin_deg
    assert finest < 2 * step and bin_deg == pytest.approx(2 * step, rel=1e-6)


def test_a_fused_fragment_gets_no_free_space_test_and_says_so(indoor, threedmatch_pair):
    """A TSDF-fused fragment was resampled in space: no viewpoint, so no free-space test,
    and the verification says why (its note, the measurement flag)."""
    src, tgt, T = threedmatch_pair
    fs, ft = indoor.features(src), indoor.features(tgt)
    v = verify(fs, ft, T, indoor.verify_params)
    assert not ft.sensor.has_viewpoint
    assert v.measurements['free_space_tested'] == 0.0
    assert v.measurements['free_space_violation'] == 0.0 == v.measurements['free_space_excess']
    assert v.note.startswith('free space not tested: ') and 'viewpoint' in v.note, v.note


@pytest.mark.parametrize('yaw_deg', [15.0, 90.0, 180.0])
def test_verify_rejects_a_wrong_pose_after_icp(outdoor, kitti_features, yaw_deg):
    """A wrong pose, refined like the pipeline's: low confidence, reason with the numbers."""
    feats, ref = kitti_features
    R = make_transform(axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.radians(yaw_deg)),
                       np.array([2.0, -1.0, 0.0]))
    T, _ = outdoor._icp(feats[2], feats[0], R @ ref['1_to_0'] @ ref['2_to_1'])
    v = verify(feats[2], feats[0], T, outdoor.verify_params)
    assert not v.accepted and v.confidence < 0.2, v
    assert 'confidence' in v.reason and 'overlap' in v.reason


def test_identical_clouds_identity_confidence_near_one(indoor, threedmatch_pair):
    src = threedmatch_pair[0]
    result = indoor.register(src, src)
    assert result.success and result.attempts == ('first',)
    np.testing.assert_allclose(result.transform, np.eye(4), atol=1e-3)
    assert result.confidence_score > 0.97
    assert result.verification.measurements['overlap_src'] > 0.99


@pytest.mark.parametrize('shape', ['plane', 'corridor'])
def test_degenerate_geometry_rejected_with_reason(indoor, shape):
    cloud = DEGENERATE[shape](np.random.default_rng(7))
    result = indoor.register(cloud + np.array([0.3, 0.1, 0.0]), cloud)
    assert not result.success and 'degenerate geometry (constraint' in result.message
    assert result.attempts == ('first',)        # no pose can fix the geometry: no escalation


def _subset(profile, names):
    return list(sets.labelled_pairs(profile, 'test', names))


@pytest.mark.parametrize('profile,names', [
    # room/201: a wrong pose at 0.859 that only the doubt step (effort.doubt_unsure) rejects
    ('indoor', {'3dmatch/4_to_0', '3dmatch/so3_0', '3dmatch/crop_0', '3dmatch_vs_kitti/1',
                'room/201'}),
    ('outdoor', {'kitti/1_to_0', 'kitti/3_to_0', 'kitti/1_to_0_yaw', 'mulran/16_to_9',
                 'kitti_vs_mulran/1_1', 'kitti/3_to_1_cropped'}),
])
def test_flag_accepts_no_wrong_pose_on_held_out_pairs(profile, names):
    """Every accepted pose is correct and >= 95% of the correct poses are accepted, on a fixed
    subset of the test split (budget cut for CI: two escalation attempts at most). The whole
    split, with the correct poses it rejects, is benchmarks/bench_verification.py's table."""
    cfg = with_overrides(profile_config(profile), {'effort.max_attempts': 2})
    reg = Registrator(cfg)
    pairs = _subset(profile, names)
    assert len(pairs) == len(names), [p.name for p in pairs]
    accepted_ok = correct = 0
    for pair in pairs:
        res = reg.register_features(reg.features(pair.src), reg.features(pair.tgt))
        ok = sets.is_correct(res.transform, pair.T_target_source, cfg.effort.distinct_deg,
                             cfg.effort.distinct_m)
        assert not (res.success and not ok), (pair.name, res.message)
        correct += ok
        accepted_ok += res.success and ok
    assert correct and accepted_ok >= 0.95 * correct, (accepted_ok, correct)


def test_escalation_runs_only_when_needed_and_is_timed(outdoor, kitti_features):
    feats, _ = kitti_features
    easy = outdoor.register_features(feats[1], feats[0])
    assert easy.success and easy.attempts == ('first',)
    assert not any(k.startswith('escalate_') for k in easy.timings_ms)
    reg = Registrator(with_overrides(outdoor.config, {'effort.other_scorer': False}))
    near = feats[0]
    far = reg.features(sets.mulran()[0][0])          # another city: nothing can verify
    hard = reg.register_features(far, near)
    assert not hard.success and hard.attempts[0] == 'first' and len(hard.attempts) > 1
    for step in hard.attempts[1:]:
        assert hard.timings_ms[f'escalate_{step}'] > 0
    assert hard.timings_ms['total'] == pytest.approx(
        sum(v for k, v in hard.timings_ms.items() if k != 'total'))


def test_top_k_alternatives_are_distinct_and_verified(outdoor, kitti_features):
    feats, ref = kitti_features
    reg = Registrator(with_overrides(outdoor.config, {'effort.top_k': 3}))
    res = reg.register_features(feats[1], feats[0])
    assert res.success and res.alternatives
    # runner-ups that ICP brings onto the chosen pose are not rivals: there may be none
    assert res.confidence_gap is None or res.confidence_gap > 0
    np.testing.assert_allclose(res.alternatives[0].transform, res.transform)
    for h in res.alternatives:
        assert h.verification.accepted
    assert 0.0 <= res.score_gap <= 1.0


def _box_faces(rng, faces, n=4000, size=3.0):
    """Points on some faces of a size^3 box: 'floor' (z=0), 'wall_x' (x=0), 'wall_y' (y=0)."""
    out = []
    for face in faces:
        uv = rng.uniform(0, size, (n, 2))
        axis = {'floor': 2, 'wall_x': 0, 'wall_y': 1}[face]
        p = np.insert(uv, axis, 0.0, axis=1)
        out.append(p + rng.normal(0, 0.003, p.shape))
    return np.concatenate(out)


def test_constraint_tells_a_dihedral_from_a_corner(indoor):
    """The room/202 case (doc/results.md): a fragment showing a floor and one wall leaves
    translation along their common edge free, and scores like a corridor; add the second wall
    (a corner, as in most room fragments) and all six degrees of freedom are pinned down."""
    rng = np.random.default_rng(3)
    dihedral = indoor.features(_box_faces(rng, ['floor', 'wall_x']))
    corner = indoor.features(_box_faces(rng, ['floor', 'wall_x', 'wall_y']))
    min_constraint = indoor.config.acceptance.min_constraint
    assert dihedral.constraint < 0.2 * min_constraint, dihedral.constraint
    assert corner.constraint > 2 * min_constraint, corner.constraint


def test_observability_label_of_the_sets(indoor):
    """verification_sets.observable, the truth-based label the benchmark counts: ICP started
    off along the weakest direction slides on a piece of a longer floor+wall (room/202's
    case) and comes back on a piece of a corner."""
    rng = np.random.default_rng(4)
    T = make_transform(axis_angle_matrix(np.array([0.0, 0.0, 1.0]), 0.1),
                       np.array([0.2, -0.1, 0.05]))
    for faces, (lo, hi), expect in ((['floor', 'wall_x'], (2.0, 4.0), False),
                                    (['floor', 'wall_x', 'wall_y'], (0.0, 2.0), True)):
        tgt = _box_faces(rng, faces, n=8000, size=6.0)
        scan = _box_faces(rng, faces, n=8000, size=6.0)       # another sampling of the scene
        piece = scan[(scan[:, 1] >= lo) & (scan[:, 1] <= hi)]  # a fragment of it
        src = (piece - T[:3, 3]) @ T[:3, :3]                   # T maps src onto tgt
        seen, worst = sets.observable(indoor, indoor.features(src), indoor.features(tgt), T)
        assert seen is expect, (faces, worst)


@pytest.mark.parametrize('profile,names', [
    ('indoor', {'3dmatch/crop_f0', '3dmatch/crop_f1', 'room/500', 'room/501', 'room/502',
                'room/503', 'rooms/540_vs_541', '3dmatch_vs_kitti/2'}),
    ('outdoor', {'mulran/4_to_0', 'mulran/9_to_0', 'mulran/14_to_0', 'street/600',
                 'kitti_vs_mulran/0_10', 'streets/620_vs_621'}),
])
def test_flag_accepts_no_wrong_pose_on_the_fresh_split(profile, names):
    """The held-out 'fresh' split (nothing tuned on it), a subset fixed by rule (the first
    crops / rooms / far MulRan pairs and one no-overlap pair per kind): every accepted pose
    is correct. Recall on the whole split: bench_verification.py --split fresh."""
    cfg = with_overrides(profile_config(profile), {'effort.max_attempts': 2})
    reg = Registrator(cfg)
    pairs = list(sets.labelled_pairs(profile, 'fresh', names))
    assert len(pairs) == len(names), [p.name for p in pairs]
    for pair in pairs:
        res = reg.register_features(reg.features(pair.src), reg.features(pair.tgt))
        ok = sets.is_correct(res.transform, pair.T_target_source, cfg.effort.distinct_deg,
                             cfg.effort.distinct_m)
        assert not (res.success and not ok), (pair.name, res.message)


def _dihedral(rng, box=0.0, n=8000, size=6.0):
    """A floor (z=0) and one wall (x=0) of size x size m, and optionally one face of a box
    (box x box m at y=3, facing along the floor-wall edge, standing at x=2)."""
    parts = [np.insert(rng.uniform(0, size, (n, 2)), axis, 0.0, axis=1) for axis in (2, 0)]
    if box:
        face = np.insert(rng.uniform(0, box, (int(n * box ** 2 / size ** 2), 2)), 1, 3.0,
                         axis=1)
        parts.append(face + np.array([2.0, 0.0, 0.0]))
    p = np.concatenate(parts)
    return p + rng.normal(0, 0.003, p.shape)


@pytest.mark.parametrize('box,pinned', [(0.0, False), (0.3, True)])
def test_slide_test_vetoes_only_geometry_that_lets_the_pose_slide(indoor, box, pinned):
    """The degeneracy test of a pose under acceptance.min_constraint (core/degeneracy.py's
    slide_test): a piece of a floor and one wall (room/202's case) lets ICP restarted off
    along their edge stay where it was started: vetoed, with the numbers. The same scene with
    one 30 x 30 cm box face across the edge scores under min_constraint too (the constraint
    score cannot tell a few facing points from normal noise), but ICP comes back: accepted,
    the slide measured."""
    rng = np.random.default_rng(5)
    T = make_transform(axis_angle_matrix(np.array([0.0, 0.0, 1.0]), 0.1),
                       np.array([0.2, -0.1, 0.05]))
    tgt, scan = _dihedral(rng, box), _dihedral(rng, box)     # two samplings of the scene
    piece = scan[(scan[:, 1] >= 1.5) & (scan[:, 1] <= 4.5)]
    src = indoor.features((piece - T[:3, 3]) @ T[:3, :3])    # T maps src onto tgt
    tgt = indoor.features(tgt)
    acc = indoor.config.acceptance
    assert max(src.constraint, tgt.constraint) < 0.2 * acc.min_constraint
    v = verify(src, tgt, T, indoor.verify_params)
    assert v.confidence >= acc.min_confidence          # so that the slide test runs
    left = v.measurements['slide_left']
    if pinned:
        assert v.accepted and left < 0.5 * acc.max_slide, v
    else:
        assert not v.accepted and left > 2 * acc.max_slide, v
        assert 'degenerate geometry (constraint' in v.reason and 'come back' in v.reason
    # the old rule (max_slide 0): the constraint score alone vetoes both
    old = with_overrides(indoor.config, {'acceptance.max_slide': 0.0})
    v0 = verify(src, tgt, T, verify_params(old))
    assert not v0.accepted and 'slide_left' not in v0.measurements


def test_slide_test_proves_nothing_on_a_copy(indoor):
    """A source that is the target's own sampling, shifted (the plane and corridor tests'
    clouds): GICP locks onto the shared sampling along a free direction, so the slide test
    answers 'copy' (left 1) and the constraint score decides."""
    cloud = DEGENERATE['corridor'](np.random.default_rng(7))
    src = indoor.features(cloud + np.array([0.3, 0.1, 0.0]))
    tgt = indoor.features(cloud)
    T = make_transform(np.eye(3), np.array([-0.3, -0.1, 0.0]))
    assert slide_test(src, tgt, T, slide_params(indoor.config)) == (1.0, 'copy')


def _verified(conf, tight, matched=3000):
    return Verification(conf, True, '', {'tight_share': tight, 'matched': float(matched),
                                         'constraint': 0.3})


def test_fits_as_tightly_allows_for_the_sampling_noise():
    chosen = _verified(0.9, 0.93)
    assert fits_as_tightly(_verified(0.9, 0.95), chosen, 2.0)       # tighter
    assert fits_as_tightly(_verified(0.9, 0.925), chosen, 2.0)      # within ~1 s.e.
    assert not fits_as_tightly(_verified(0.9, 0.88), chosen, 2.0)   # ~7 s.e. looser
    assert fits_as_tightly(_verified(0.9, 0.88), chosen, 1000.0)    # confidence alone
    assert not fits_as_tightly(_verified(0.9, 0.91, matched=100000), chosen, 2.0)
    assert fits_as_tightly(Verification(0.0, False, 'pre-filter', {}), chosen, 2.0)


@pytest.mark.parametrize('rival_conf,rival_tight,ambiguous', [
    (0.88, 0.93, True),      # about as confident and as tight: a symmetric scene
    (0.88, 0.80, False),     # as confident, but its pairs spread: chance partners
    (0.60, 0.95, False),     # as tight, but far less confident
])
def test_ambiguity_needs_a_rival_about_as_confident_and_as_tight(indoor, rival_conf,
                                                                 rival_tight, ambiguous):
    """Registrator's ambiguity rule on a chosen pose under effort.sure_confidence and one
    distinct rival (1 m away)."""
    eff = indoor.config.effort
    assert 0.9 < eff.sure_confidence and 0.88 > 0.9 - eff.ambiguity_margin > 0.6
    clouds = SimpleNamespace(constraint=0.3)

    def candidate(v, t):
        return Candidate(make_transform(np.eye(3), np.array([t, 0.0, 0.0])),
                         np.zeros((10, 6), np.float32), np.ones(10, bool), 1.0, 'icp', v, '')

    chosen = candidate(_verified(0.9, 0.93), 0.0)
    rival = candidate(_verified(rival_conf, rival_tight), 1.0)
    verdict = decide(chosen, [rival], decision_params(indoor.config), constraint=0.3)
    assert verdict.accepted is not ambiguous, verdict
    assert (verdict.rule == 'ambiguous') is ambiguous
    assert verdict.text.startswith('ambiguous: ' if ambiguous else 'ok (confidence 0.900')
    # the pipeline's result carries the same verdict
    best = Attempt('first', clouds, clouds, chosen.corr, None, chosen)
    res = indoor._result(best, [best], [rival], {})
    assert res.success is verdict.accepted and res.message == f'nsm+icp: {verdict.text}'


@pytest.mark.parametrize('chosen_conf,rival_conf,ambiguous', [
    (0.90, 0.88, True),      # a distinct pose about as confident: a symmetric scene
    (0.90, 0.60, False),     # further than effort.ambiguity_margin below
    (0.97, 0.96, False),     # sure (>= effort.sure_confidence): rivals are not consulted
])
def test_ambiguity_rule(indoor, chosen_conf, rival_conf, ambiguous):
    """Registrator's ambiguity rule on a chosen pose and one distinct rival (1 m away) that
    fits as tightly: the pose is rejected as ambiguous when it is under
    effort.sure_confidence and the rival verifies within effort.ambiguity_margin of it."""
    eff = indoor.config.effort
    assert 0.90 < eff.sure_confidence < 0.97 and 0.88 > 0.9 - eff.ambiguity_margin > 0.6
    clouds = SimpleNamespace(constraint=0.3)

    def candidate(v, t):
        return Candidate(make_transform(np.eye(3), np.array([t, 0.0, 0.0])),
                         np.zeros((10, 6), np.float32), np.ones(10, bool), 1.0, 'icp', v, '')

    chosen = candidate(_verified(chosen_conf, 0.93), 0.0)
    rival = candidate(_verified(rival_conf, 0.93), 1.0)
    best = Attempt('first', clouds, clouds, chosen.corr, None, chosen)
    res = indoor._result(best, [best], [rival], {})
    assert res.success is not ambiguous, res.message
    assert ('ambiguous' in res.message) is ambiguous
    assert res.confidence_gap == pytest.approx(chosen_conf - rival_conf)


@pytest.mark.parametrize('found_m,found_conf,found_tight,seeds_m,doubt,outcome', [
    (1.0, 0.97, 0.93, 0.0, True, 'ambiguous'),   # a distinct pose verifies higher, as tight
    (1.0, 0.97, 0.97, 0.0, True, 'promoted'),    # ... and clearly tighter: the true pose
    (1.0, 0.80, 0.93, 0.0, True, 'ambiguous'),   # a distinct pose verifies about as well
    (0.05, 0.97, 0.93, 0.0, True, 'ok'),         # it finds the same pose again: no doubt left
    (3.0, 0.10, 0.93, 0.0, True, 'ok'),          # a rejected pose, but seeds near ours
    (3.0, 0.10, 0.93, 3.0, True, 'not reproduced'),   # no seed near ours (two different rooms)
    (1.0, 0.97, 0.93, 0.0, False, 'ok'),         # effort.doubt_unsure off: runner-ups alone
])
def test_unsure_pose_without_rivals_is_doubted_by_the_wider_search(indoor, found_m, found_conf,
                                                                   found_tight, seeds_m, doubt,
                                                                   outcome):
    """An accepted pose under effort.sure_confidence that no runner-up makes ambiguous is
    checked against the effort.keypoints search. A distinct pose found there that verifies
    higher and fits clearly tighter replaces it (synthetic room/201: the right pose's
    hypotheses carried too few FPFH inliers to be among the runner-ups; it verifies at 0.986
    against 0.859); one that verifies as well makes it ambiguous; none of that search's
    hypotheses near it leaves it unreproduced (rooms/760_vs_761: two different box rooms)."""
    reg = Registrator(with_overrides(indoor.config, {'effort.doubt_unsure': doubt}))
    clouds = SimpleNamespace(constraint=0.3, timings_ms={})

    def estimate(t):
        return SimpleNamespace(hypotheses=make_transform(np.eye(3), np.array([t, 0, 0]))[None],
                               support=np.array([10]), agreement=1.0)

    def candidate(conf, t, tight=0.93):
        return Candidate(make_transform(np.eye(3), np.array([t, 0.0, 0.0])),
                         np.zeros((10, 6), np.float32), np.ones(10, bool), 1.0, 'icp',
                         _verified(conf, tight), '')

    first = Attempt('first', clouds, clouds, np.zeros((10, 6), np.float32), estimate(0.0),
                    candidate(0.85, 0.0))
    searched = []

    def escalate(step, src, tgt):
        searched.append(step)
        return Attempt(step, src, tgt, first.corr, estimate(seeds_m),
                       candidate(found_conf, found_m, found_tight))

    reg._attempt = lambda *args, **kw: first
    reg._rivals = lambda *args, **kw: []            # no runner-up comes near
    reg._twins = lambda *args, **kw: []             # nor a twin (tested on its own)
    reg._escalate = escalate
    res = reg.register_features(clouds, clouds)
    assert searched == (['keypoints'] if doubt else [])
    assert res.success is (outcome in ('ok', 'promoted')), res.message
    if res.success:
        assert res.transform[0, 3] == (found_m if outcome == 'promoted' else 0.0)
    assert ('found by the 5000-keypoint search, promoted' in res.message) is (
        outcome == 'promoted')
    assert ('ambiguous' in res.message) is (outcome == 'ambiguous')
    assert ('not reproduced' in res.message) is (outcome == 'not reproduced')
    assert ('doubt_keypoints' in res.timings_ms) is doubt


@pytest.mark.parametrize('support,rival_conf,rival_tight,old_tight,outcome', [
    ((10, 9), 0.99, 0.93, 0.90, 'promoted'),   # verifies higher, the first choice is looser
    ((10, 9), 0.99, 0.93, 0.93, 'ambiguous'),  # ... but the first choice fits as tightly
    ((10, 9), 0.99, 0.85, 0.93, 'kept'),       # verifies higher from chance partners (looser)
    ((10, 9), 0.70, 0.93, 0.93, 'kept'),       # verifies far lower: the first choice stays
    ((10, 3), 0.99, 0.93, 0.90, 'unchecked'),  # no close runner-up: a sure pose stands
])
def test_sure_pose_with_a_close_runner_up_is_checked_against_it(indoor, support, rival_conf,
                                                                rival_tight, old_tight,
                                                                outcome):
    """A sure pose whose FPFH runner-up has nearly its support (score_gap < effort.rival_gap:
    a symmetric or repetitive scene) must beat its rivals: synthetic room/748's first choice
    (0.981, 120 deg off) lost to the true pose (0.990), which came from a runner-up."""
    eff = indoor.config.effort
    assert (1 - support[1] / support[0] < eff.rival_gap) is (outcome != 'unchecked')
    clouds = SimpleNamespace(constraint=0.3, timings_ms={})
    first_T = make_transform(np.eye(3), np.zeros(3))
    rival_T = make_transform(np.eye(3), np.array([1.0, 0.0, 0.0]))
    estimate = SimpleNamespace(hypotheses=np.stack([first_T, rival_T]),
                               support=np.array(support), agreement=1.0)

    def candidate(T, conf, tight):
        return Candidate(T, np.zeros((10, 6), np.float32), np.ones(10, bool), 1.0, 'icp',
                         _verified(conf, tight), '')

    first = Attempt('first', clouds, clouds, np.zeros((10, 6), np.float32), estimate,
                    candidate(first_T, 0.98, old_tight))
    consulted = []

    def rivals(attempt, count, far=False, tries=None):
        consulted.append((far, tries))
        return [candidate(rival_T, rival_conf, rival_tight)]

    reg = Registrator(indoor.config)
    reg._attempt = lambda *args, **kw: first
    reg._rivals = rivals
    reg._twins = lambda *args, **kw: []
    res = reg.register_features(clouds, clouds)
    # a contested sure pose: a bounded number of runner-ups, which may keep far ICP poses
    assert consulted == ([] if outcome == 'unchecked' else [(True, eff.rival_tries)])
    assert res.transform[0, 3] == (1.0 if outcome in ('promoted', 'ambiguous') else 0.0)
    assert res.success is (outcome != 'ambiguous'), res.message
    assert ('promoted over the first choice' in res.message) is (outcome == 'promoted')
    assert ('ambiguous' in res.message) is (outcome == 'ambiguous')


@pytest.mark.parametrize('chosen_conf,support,twin_conf,twin_tight,outcome', [
    (0.85, (10, 1), 0.80, 0.93, 'ambiguous'),   # unsure, a twin verifies about as well
    (0.85, (10, 1), 0.95, 0.93, 'ambiguous'),   # ... or better: never promoted in its place
    (0.85, (10, 1), 0.40, 0.93, 'ok'),          # the twin verifies far lower
    (0.99, (10, 9), 0.97, 0.93, 'ambiguous'),   # sure but contested (a repetitive scene)
    (0.99, (10, 1), 0.97, 0.93, 'unchecked'),   # sure, uncontested: one verification only
])
def test_a_twin_along_the_least_constrained_translation_makes_a_pose_ambiguous(
        indoor, chosen_conf, support, twin_conf, twin_tight, outcome):
    """Shelves, bays and colonnades repeat: an unsure or contested pose must beat its twins
    (ICP started along the target's least constrained translations, hypotheses.twin_starts)
    as it beats its rivals; a twin never replaces it, and a sure uncontested pose pays for
    no twin search."""
    clouds = SimpleNamespace(constraint=0.3, timings_ms={})
    first_T = make_transform(np.eye(3), np.zeros(3))
    twin_T = make_transform(np.eye(3), np.array([0.7, 0.0, 0.0]))
    rival_T = make_transform(np.eye(3), np.array([5.0, 0.0, 0.0]))
    estimate = SimpleNamespace(hypotheses=np.stack([first_T, rival_T]),
                               support=np.array(support), agreement=1.0)

    def candidate(T, conf, tight, origin=''):
        return Candidate(T, np.zeros((10, 6), np.float32), np.ones(10, bool), 1.0, 'icp',
                         _verified(conf, tight), '', origin)

    first = Attempt('first', clouds, clouds, np.zeros((10, 6), np.float32), estimate,
                    candidate(first_T, chosen_conf, 0.93))
    probed = []

    def twins(attempt, rivals):
        probed.append(attempt.chosen.transform[0, 3])
        return [candidate(twin_T, twin_conf, twin_tight, 'a twin 0.70 m along the least '
                                                         'constrained translation')]

    reg = Registrator(with_overrides(indoor.config, {'effort.doubt_unsure': False}))
    reg._attempt = lambda *args, **kw: first
    reg._rivals = lambda *args, **kw: [candidate(rival_T, 0.05, 0.5)]
    reg._twins = twins
    res = reg.register_features(clouds, clouds)
    assert probed == ([] if outcome == 'unchecked' else [0.0])
    assert res.transform[0, 3] == 0.0                     # the twin never replaces the pose
    assert res.success is (outcome != 'ambiguous'), res.message
    assert ('ambiguous' in res.message and 'a twin 0.70 m' in res.message) is (
        outcome == 'ambiguous'), res.message


def test_twin_starts_move_along_the_least_constrained_translations():
    """A corridor along y (walls facing x, a floor facing z) constrains y least, then x: the
    starts lie along +-y and +-x at 4 and 8 overlap radii."""
    from gpinet_ros.core.hypotheses import TWIN_SHIFT_RADII, twin_starts

    rng = np.random.default_rng(0)
    normals = np.concatenate([np.tile([1.0, 0, 0], (300, 1)), np.tile([0, 0, 1.0], (500, 1))])
    normals += rng.normal(0, 0.05, normals.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    T = make_transform(np.eye(3), np.array([1.0, 2.0, 3.0]))
    starts = twin_starts(T, normals, 0.1)
    moves = starts[:, :3, 3] - T[:3, 3]
    assert len(starts) == 2 * 2 * len(TWIN_SHIFT_RADII)
    assert np.allclose(starts[:, :3, :3], np.eye(3))
    lengths = sorted(np.round(np.linalg.norm(moves, axis=1), 6))
    assert lengths == sorted([0.1 * k for k in TWIN_SHIFT_RADII] * 4)
    first, second = np.abs(moves[:4] / np.linalg.norm(moves[:4], axis=1, keepdims=True)), \
        np.abs(moves[4:] / np.linalg.norm(moves[4:], axis=1, keepdims=True))
    assert (first[:, 1] > 0.99).all() and (second[:, 0] > 0.95).all()


def test_symmetric_room_registers_to_the_true_pose(indoor):
    """Synthetic room/748 (calibration split): the FPFH's best pose is 120 deg off yet verifies
    at 0.98; the true pose is a runner-up 14 deg off its hypothesis, beyond
    refine.max_correction_deg, which ICP brings home. The far ICP pose is judged by
    verification and the contested first choice loses to it."""
    pair = next(iter(sets.labelled_pairs('indoor', 'calib_extra', {'room/748'})))
    res = indoor.register(pair.src, pair.tgt)
    assert sets.is_correct(res.transform, pair.T_target_source, 15.0, 0.3), res.message
    assert res.success and 'promoted over the first choice' in res.message, res.message
    assert 'icp beyond max_correction' in res.message


def test_same_mode_hypotheses_are_not_rivals():
    """A hypothesis resting mostly on the chosen pose's inliers is that pose from another seed
    (left out of score_gap and of the rival check); one on other correspondences is a rival,
    however the supports compare."""
    from gpinet_ros.core.hypotheses import same_mode, score_gap

    rng = np.random.default_rng(5)
    src = rng.uniform(-3, 3, (300, 3))
    rival_R = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.radians(90.0))
    # 0-99 fit the identity, 100-159 the 90 deg rival, the rest fit neither
    tgt = np.concatenate([src[:100], src[100:160] @ rival_R.T, rng.uniform(-3, 3, (140, 3))])
    corr = np.hstack([src, tgt]).astype(np.float32)
    chosen = np.eye(4)
    chosen_mask = np.zeros(300, bool)
    chosen_mask[:100] = True
    nearby = make_transform(np.eye(3), np.array([0.35, 0.0, 0.0]))   # distinct, same inliers
    nearby_mask = np.linalg.norm(src + [0.35, 0, 0] - tgt, axis=1) < 0.5
    assert nearby_mask[:100].all() and nearby_mask[100:160].mean() < 0.5
    rival = make_transform(rival_R, np.zeros(3))
    assert same_mode(corr, nearby, chosen_mask, 0.5, 0.5)
    assert not same_mode(corr, nearby, chosen_mask, 0.5, 0.0)          # 0 turns it off
    assert not same_mode(corr, rival, chosen_mask, 0.5, 0.5)
    est = SimpleNamespace(hypotheses=np.stack([chosen, nearby, rival]),
                          support=np.array([100, 95, 60]))
    assert score_gap(est, corr, chosen, chosen_mask, 15.0, 0.3, 0.5, 0.5) == pytest.approx(0.4)
    # same_mode_share 0, as before: the nearby seed counts
    assert score_gap(est, corr, chosen, chosen_mask, 15.0, 0.3, 0.0, 0.5) == pytest.approx(0.05)
    est.support = np.array([100, 95, 0])
    assert score_gap(est, corr, chosen, chosen_mask, 15.0, 0.3, 0.5, 0.5) == 1.0  # no other


def test_distinct_mask_and_order_agree_with_the_pairwise_check():
    """The vectorised distinct_mask is `distinct` for every pose (a non-finite one too), and
    distinct_order keeps exactly the hypotheses the pairwise rule keeps (finite ones)."""
    from gpinet_ros.core.hypotheses import distinct, distinct_mask, distinct_order

    rng = np.random.default_rng(3)
    hyps = np.tile(np.eye(4), (120, 1, 1))
    for h in hyps:
        axis = rng.normal(size=3)
        h[:3, :3] = axis_angle_matrix(axis / np.linalg.norm(axis), np.radians(rng.uniform(0, 30)))
        h[:3, 3] = rng.normal(scale=0.2, size=3)
    hyps[5, 0, 0] = np.nan
    mask = distinct_mask(hyps, hyps[0], 15.0, 0.3)
    pairwise = np.array([distinct(h, hyps[0], 15.0, 0.3) for h in hyps])
    np.testing.assert_array_equal(mask, pairwise)
    assert 0 < mask.sum() < len(hyps) - 1 and mask[5]          # both outcomes occur
    hyps[5] = np.eye(4)          # the pairwise rule lets a non-finite kept pose block the rest
    support = rng.integers(0, 20, len(hyps))
    kept: list[int] = []
    for i in np.argsort(-support, kind='stable'):
        if support[i] > 0 and all(distinct(hyps[i], hyps[j], 15.0, 0.3) for j in kept):
            kept.append(int(i))
    assert distinct_order(hyps, support, 15.0, 0.3) == kept


def _pose_at(x, conf, tight=0.93, prefilter=''):
    v = _verified(conf, tight) if not prefilter else Verification(0.0, False, 'pre-filter', {})
    return Candidate(make_transform(np.eye(3), np.array([x, 0.0, 0.0])),
                     np.zeros((10, 6), np.float32), np.ones(10, bool), 1.0, 'icp', v, prefilter)


def test_decide_states_the_rules_with_their_reasons(indoor):
    """decide, the one place a verdict is formed: a sure pose stands against a close rival
    unless contested; an unsure pose the wider search does not reproduce is refused; no pose,
    a pre-filtered pose and one on degenerate clouds say why."""
    p = decision_params(indoor.config)
    sure, close = _pose_at(0.0, 0.98), _pose_at(1.0, 0.97)
    assert decide(sure, [close], p).accepted
    contested = decide(sure, [close], p, contested=True)
    assert not contested.accepted and contested.rule == 'ambiguous'
    assert '1.00 m away' in contested.text
    assert decide(sure, [_pose_at(0.05, 0.97)], p, contested=True).accepted   # not distinct
    unsure = _pose_at(0.0, 0.85)
    far_search = SimpleNamespace(hypotheses=make_transform(np.eye(3), np.array([3.0, 0, 0]))[None])
    doubt = Attempt('keypoints', None, None, None, far_search, None)
    missing = decide(unsure, [], p, doubt=doubt)
    assert missing.rule == 'not reproduced' and 'none of the 1 hypotheses' in missing.text
    near_search = SimpleNamespace(hypotheses=np.eye(4)[None])
    assert decide(unsure, [], p, doubt=Attempt('keypoints', None, None, None, near_search,
                                               None)).accepted
    assert decide(None, [], p, why='only 2 correspondences').text == 'only 2 correspondences'
    filtered = _pose_at(0.0, 0.0, prefilter='3 inliers < acceptance.min_inliers 5')
    assert decide(filtered, [], p).text == '3 inliers < acceptance.min_inliers 5'
    old = decision_params(with_overrides(indoor.config, {'acceptance.max_slide': 0.0}))
    flat = decide(filtered, [], old, constraint=0.001)
    assert flat.rule == 'degenerate' and flat.text.startswith('degenerate geometry (constraint '
                                                              '0.001')


def test_promotion_and_doubt_rules(indoor):
    p = decision_params(indoor.config)
    first = Attempt('first', None, None, None, None, _pose_at(0.0, 0.90, tight=0.90))
    tighter = _pose_at(1.0, 0.97, tight=0.95)
    best, rivals, promoted = promote(first, [tighter], p)
    assert promoted and best.chosen.transform[0, 3] == 1.0
    assert 'promoted over the first choice (confidence 0.900)' in best.chosen.origin
    assert [c.origin for c in rivals] == ['the first choice']
    assert not promote(first, [_pose_at(1.0, 0.97, tight=0.80)], p)[2]      # looser
    assert should_doubt(first.chosen, [], p)
    assert not should_doubt(first.chosen, [_pose_at(1.0, 0.85)], p)          # ambiguous first
    assert not should_doubt(_pose_at(0.0, 0.98), [], p)                      # sure


def test_verification_model_file_is_checked(tmp_path):
    """The shipped model files load with what they were fitted on; a file with the wrong
    features, a non-finite weight, another profile or broken JSON is refused by name."""
    import json

    for profile in ('indoor', 'outdoor'):
        model = shipped_model(profile)
        assert len(model.weights) == 5 and model.fitted_on['splits'] == ['calib']
        assert model.date and 'fit_verification' in model.command
    good = json.loads(shipped_model('indoor').to_json())
    bad = {'names.json': dict(good, feature_names=['overlap', 'tight_share']),
           'nan.json': dict(good, weights=[1.0, float('nan'), 1.0, 1.0, 1.0]),
           'short.json': dict(good, weights=[1.0, 1.0]),
           'text.json': dict(good, intercept='-9.7'),
           'profile.json': dict(good, profile='outdoor')}
    for name, data in bad.items():
        (tmp_path / name).write_text(json.dumps(data))
        with pytest.raises(ValueError, match=name):
            load_model(tmp_path / name, 'indoor')
    (tmp_path / 'broken.json').write_text('{"profile": ')
    with pytest.raises(ValueError, match='not a JSON verification model'):
        load_model(tmp_path / 'broken.json', 'indoor')
    with pytest.raises(ValueError, match='cannot read'):
        load_model(tmp_path / 'missing.json', 'indoor')
    (tmp_path / 'good.json').write_text(json.dumps(good))
    assert load_model(tmp_path / 'good.json', 'indoor') == shipped_model('indoor')

"""The paired comparison evaluate_hard reports: which pairs one method registers and the
other does not, and whether such a split means anything."""

import pytest

from gpinet_ros.learning.evaluate_hard import markdown, paired, sign_test


def test_sign_test_is_exact_and_symmetric():
    assert sign_test(0, 0) == 1.0
    assert sign_test(3, 3) == 1.0
    assert sign_test(5, 0) == pytest.approx(2 / 32)       # all five discordant pairs one way
    assert sign_test(2, 9) == sign_test(9, 2) == pytest.approx(2 * (1 + 11 + 55) / 2 ** 11)
    assert sign_test(2, 1) > 0.5                           # a pair or two is not a difference


def test_paired_counts_only_discordant_pairs():
    successes = {'crops': {'nsm': [True, False, True, False, True],
                           'gpinet:a.pt': [True, True, False, True, True],
                           'gpinet:b.pt': [False, False, False, False, True]}}
    got = paired(successes, {'gpinet:a.pt': 'nsm', 'gpinet:b.pt': 'gpinet:a.pt'})
    assert got['crops']['gpinet:a.pt'] == {'vs': 'nsm', 'won': 2, 'lost': 1,
                                           'p': pytest.approx(1.0)}
    assert got['crops']['gpinet:b.pt']['won'] == 0
    assert got['crops']['gpinet:b.pt']['lost'] == 3
    assert paired(successes, {'gpinet:c.pt': 'nsm'}) == {}  # unknown methods are skipped


def test_markdown_lists_the_paired_table():
    report = {'profile': 'indoor', 'sets': {}, 'bins': {},
              'paired': {'crops': {'gpinet:b.pt vs first': {'vs': 'gpinet:a.pt', 'won': 1,
                                                            'lost': 4, 'p': 0.375}}}}
    text = '\n'.join(markdown(report))
    assert '| crops | gpinet:b.pt | gpinet:a.pt | 1 | 4 | 0.375 |' in text


def test_agreement_counts_correspondences_under_a_pose():
    import numpy as np

    from gpinet_ros.core.config import profile_config
    from gpinet_ros.learning.evaluate_hard import _agreement

    rng = np.random.default_rng(0)
    src = rng.uniform(-2, 2, (30, 3))
    shift = np.eye(4)
    shift[0, 3] = 1.0                                    # a wrong pose: 1 m along x
    corr = np.hstack([src, src])                         # 10 agree with identity (the truth)
    corr[10:30, 3:] += shift[:3, 3]                      # 20 agree with the shift
    config = profile_config('indoor')
    assert _agreement(corr, np.eye(4), config) == 10
    assert _agreement(corr, shift, config) == 20
    corr[20:30, 3:] = rng.uniform(5, 9, (10, 3))         # 10 of them moved away
    assert _agreement(corr, shift, config) == 10


def test_paired_skips_empty_bins():
    assert paired({'overlap <25%': {'nsm': [], 'gpinet:a.pt': []}}, {'gpinet:a.pt': 'nsm'}) == {}

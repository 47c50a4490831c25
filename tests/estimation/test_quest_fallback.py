"""QUEST where Newton's method does not settle (issue 12, item 17: the message told a
command-line user to "use method='q-method'", which no command offers)."""

import numpy as np

from alignest.estimation import attitude as at
from alignest.estimation.attitude import solve_wahba

# two stars 0.01 rad apart: a near-double largest root, Newton stalls at rounding level
REF = [[0.18881711923692265, -0.19839032737660414, 0.9617636786063786],
       [0.18914915134970073, -0.20815486258043117, 0.959632300273292]]
OBS = [[-0.7755886368428078, 0.5871036413153481, 0.23188699996889525],
       [-0.7743491142399618, 0.5848458289129399, 0.24153427433580266]]


def test_newton_does_not_settle_on_this_frame():
    v, w, a = at._pairs(np.array(REF), np.array(OBS), None, None)
    b = at._profile_matrix(v, w, a) / 2.0
    _, cond, ok = at._quest_raw(b[None] @ at._FLIPS, np.ones(4))
    assert not ok[np.argmax(cond)]  # the case the fallback is for


def test_quest_falls_back_to_the_eigenvector_and_agrees_with_svd():
    quest = solve_wahba(REF, OBS, method="quest")
    svd = solve_wahba(REF, OBS, method="svd")
    qm = solve_wahba(REF, OBS, method="q-method")
    np.testing.assert_allclose(quest.attitude, qm.attitude, atol=1e-12)
    np.testing.assert_allclose(quest.attitude, svd.attitude, atol=1e-9)
    # in a batch, only the stalled frame is solved by the q-method; the others keep QUEST
    rng = np.random.default_rng(3)
    good_ref = rng.normal(size=(5, 3))
    good_ref /= np.linalg.norm(good_ref, axis=1)[:, None]
    rot = solve_wahba(REF, OBS, method="svd").attitude
    good_obs = good_ref @ rot.T
    ref = np.stack([np.vstack([REF] * 3)[:5], good_ref])
    obs = np.stack([np.vstack([OBS] * 3)[:5], good_obs])
    batch = solve_wahba(ref, obs, method="quest")
    np.testing.assert_allclose(batch.attitude[1], rot, atol=1e-12)
    np.testing.assert_allclose(batch.attitude[0], solve_wahba(ref[0], obs[0],
                                                              method="svd").attitude,
                               atol=1e-9)

"""The helpers of the shared iteration: the covariance of an information matrix."""

import numpy as np
import pytest

from alignest.errors import UnobservableError
from alignest.estimation._iterate import (
    ILL_CONDITIONED,
    SingularInformationError,
    information_inverse,
    parameter_namer,
)
from alignest.params import Layout


def test_inverse_of_a_positive_definite_matrix():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(40, 6)) * 10.0 ** rng.uniform(-4, 4, 6)
    info = a.T @ a
    cov = information_inverse(info)
    assert np.array_equal(cov, cov.T)
    ref = np.linalg.inv(info)
    d = np.sqrt(np.diag(ref))
    assert np.max(np.abs(cov - ref) / np.outer(d, d)) < 1e-10
    assert information_inverse(np.zeros((0, 0))).shape == (0, 0)


def test_not_positive_definite_names_the_parameter():
    a = np.random.default_rng(1).normal(size=(10, 3))
    a[:, 1] = 0.0  # the second parameter changes nothing
    with pytest.raises(SingularInformationError) as err:
        information_inverse(a.T @ a, ("p5", "p6", "p7"))
    assert err.value.index == 1
    assert str(err.value) == (
        "the final information matrix is not positive definite (leading minor 2): free "
        "parameter 'p6' is not determined by the data given the parameters before it (fix "
        "it, or add measurements that constrain it)")
    # an UnobservableError (a clean one-line error) and the LinAlgError it was before
    assert isinstance(err.value, UnobservableError)
    assert isinstance(err.value, np.linalg.LinAlgError)


def test_ill_conditioned_names_the_parameter():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(10, 3))
    e = rng.normal(size=10)
    a[:, 2] = a[:, 0] + 1e-7 * e  # p7 is p5 to 1e-7: about 1e-14 of its information
    with pytest.raises(SingularInformationError, match=r"singular to working precision: "
                       r"free parameter 'p7' keeps \S+ of its information") as err:
        information_inverse(a.T @ a, ("p5", "p6", "p7"))
    assert err.value.index == 2
    a[:, 2] = a[:, 0] + 1e-5 * e  # 1e-10 of it: digits to give
    info = a.T @ a
    assert np.linalg.cholesky(info)[2, 2] ** 2 / info[2, 2] > ILL_CONDITIONED
    assert np.isfinite(information_inverse(info)).all()


def test_names_of_the_stacked_parameters():
    lay = Layout.from_names(["p5", "a", "b"], frame={"a", "b"})
    name = parameter_namer(lay, 2)
    assert [name(j) for j in range(6)] == ["p5", "a of frame 0", "b of frame 0",
                                           "a of frame 1", "b of frame 1", "x[5]"]
    with pytest.raises(SingularInformationError, match="'b of frame 0'"):
        info = np.eye(5)
        info[2, 2] = 0.0
        information_inverse(info, name)

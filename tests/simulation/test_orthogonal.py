"""The 'orthogonal' constraint set (beyond the paper) and population quadrature."""

import numpy as np
import pytest

from alignest.constraints import constraint_set, constraint_set_names
from alignest.constraints_orthogonal import orthogonal_metric
from alignest.errors import InputError
from alignest.geometry.star_field import population_expectation, sample_focal_plane
from alignest.instruments.shuster_lopes import sensor_layout


def test_population_expectation_matches_exact_moments():
    t = np.tan(np.radians(10.0))
    m = population_expectation(lambda xy: xy[:, 0] ** 2 * xy[:, 1] ** 4, 20.0,
                               "uniform-focal-plane")
    assert m == pytest.approx((t**2 / 3) * (t**4 / 5), rel=1e-13)
    # uniform-angle: E[tan^2 a] = tan(h)/h - 1 for a ~ U(-h, h)
    h = np.radians(10.0)
    m2 = population_expectation(lambda xy: xy[:, 0] ** 2, 20.0, "uniform-angle")
    assert m2 == pytest.approx(np.tan(h) / h - 1.0, rel=1e-12)


def test_population_expectation_is_the_sample_limit():
    rng = np.random.default_rng(3)
    xy = sample_focal_plane(rng, 400_000, 30.0, "uniform-angle")
    fun = lambda p: (1 + p[:, 1] ** 2) * p[:, 0] ** 2  # noqa: E731
    assert population_expectation(fun, 30.0) == pytest.approx(np.mean(fun(xy)), rel=5e-3)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
@pytest.mark.parametrize("dist", ["uniform-angle", "uniform-focal-plane"])
def test_distortion_space_is_orthogonal_to_the_rotations(order, dist):
    lay = sensor_layout(order, "orthogonal", fov_deg=20.0, distribution=dist)
    c = orthogonal_metric(order, 20.0, dist)
    t_coeff = lay.T_global[3:]  # coefficients as functions of the free parameters
    scale = np.max(np.abs(c))
    assert np.max(np.abs(c @ t_coeff)) < 1e-12 * scale
    assert lay.n_free_global == 3 + len(lay.names[3:]) - 3  # three constraints, like eq 26
    assert {"a00", "b00", "b10"} <= set(lay.names) - set(lay.free_global)


def test_order2_ties_generalise_eq26():
    cs = constraint_set("orthogonal", 2, fov_deg=20.0, distribution="uniform-angle")
    assert "orthogonal" in constraint_set_names()
    assert cs.ties["b10"].terms == {"a01": pytest.approx(1.0, abs=1e-12)}
    b00 = cs.ties["b00"].terms
    assert set(b00) == {"a11", "b20", "b02"} and all(v < 0 for v in b00.values())
    a00 = cs.ties["a00"].terms
    assert set(a00) == {"a20", "a02", "b11"}


def test_orthogonal_needs_the_field():
    with pytest.raises(InputError, match="needs distortion order >= 1"):
        constraint_set("orthogonal", 0, fov_deg=20.0)
    with pytest.raises(InputError, match="depends on the field of view"):
        constraint_set("orthogonal", 2)


def test_population_information_is_block_diagonal():
    """With 'orthogonal', the population information between theta and the free
    coefficients vanishes (it does not with 'shuster-lopes' at order 3)."""
    from alignest.instruments.shuster_lopes import sensor_chain

    chain = sensor_chain(3)

    def info(constraints):
        lay = sensor_layout(3, constraints, fov_deg=20.0)

        def fun(xy):
            j = chain.evaluate(xy, lay.full()).dy_dp @ lay.T_global
            return np.einsum("mki,mkj->mij", j, j)

        return population_expectation(fun, 20.0)

    f_orth, f_sl = info("orthogonal"), info("shuster-lopes")
    cross = lambda f: np.max(np.abs(f[:3, 3:])) / np.max(np.abs(f[:3, :3]))  # noqa: E731
    assert cross(f_orth) < 1e-12
    assert cross(f_sl) > 1e-2

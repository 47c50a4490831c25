"""The truth of a simulated star tracker in the terms of a calibration with another F or centre.

A focal-plane calibration's parameters are relative to the a priori pixel geometry
it was run with (``--focal-px F``, ``--centre C``: ``x_fp = (u - C) / F``); the
truth file's are relative to the simulation's. When the two differ, the same
camera has other parameters: a change of ``F`` is the scale terms ``a10, b01``,
a shift of ``C`` a rotation (``theta1, theta2``, with the shuster-lopes set's
``a00 = b00 = 0``) and a re-centred polynomial (docs/star_tracker_calibration.md,
"Pixel conversion"), so a correct fit with another ``F`` or ``C`` would be
compared with the wrong numbers.

:func:`map_truth` therefore writes the true camera in the calibration's terms:
the parameters ``p'`` of the calibration's own model (its distortion, order and
constraint set) that reproduce the true pixel of every direction over the detector,

    C_c + F_c M_c(x; p')  =  C_t + F_t M_t(x; p_t)      for x on a grid,

where ``M(x; p)`` is the sensor chain (rotation ``R(theta)``, eq 15, then the
distortion, eqs 10 or Brown-Conrady) of the a priori focal-plane point ``x`` and
``t``, ``c`` mark the truth and the calibration. ``p'`` is the least-squares
solution (Gauss-Newton on the chain's analytic parameter Jacobian, eqs 55-60,
through the constraint set's fixed values and ties, :func:`structural`), and the
largest remaining pixel difference, ``residual_px``, says how well the
calibration's model can be the true camera at all.

A parameter the user held (``--fix``, ``--calibration``, a Brown-Conrady principal
point held at ``--centre``) is a claim about the camera, not part of the model, so
it is mapped free: its true value in the calibration's terms is shown beside the
held one (holding it at the calibration's value let the mapped truth absorb a wrong
hold into the other coefficients just as the fit had). Each held parameter is then
tried alone: the best camera with it held misses the true one by ``miss_px``
(:attr:`MappedTruth.held`), to be judged against the calibration's own precision,
:func:`camera_sigma_px`.
The rotation ``R(theta')`` of the mapped truth against the truth's own
``R(theta_t)`` is the common rotation of the two sensor frames,
``dR = R(theta') R(theta_t)^T``: with an estimated attitude each true frame
attitude is compared as ``dR A_true``.

The camera itself is compared too, in pixels: ``C_c + F_c M_c(x; p_cal)``
against the true pixel over the same grid (``camera_max_px``), which needs no
parameter to be like the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["MappedTruth", "pixel_geometry", "needs_mapping", "map_truth", "structural",
           "camera_sigma_px", "GRID_POINTS"]

#: grid points per detector axis on which the true camera is reproduced
GRID_POINTS = 21

#: relative difference of F or C below which no mapping is needed
SAME_GEOMETRY = 1e-12

THETA = ("theta1", "theta2", "theta3")


@dataclass(frozen=True)
class MappedTruth:
    """The truth in the terms of a calibration's pixel geometry.

    Attributes
    ----------
    values : dict of str to float
        Every parameter of the calibration's model (``theta1..3`` included), true
        camera in the calibration's ``F`` and ``C``.
    rotation : ndarray, shape (3, 3)
        ``dR = R(theta') R(theta_t)^T``, the calibration's sensor axes from the truth's.
    residual_px : float
        Largest pixel difference between the mapped and the true camera over the grid.
    camera_max_px, camera_median_px : float
        Largest and median pixel difference between the *calibrated* camera and the
        true one over the grid (with an estimated attitude, about the common rotation
        ``dR``).
    region : str
        Where the grid lies, in words.
    held : tuple of dict
        Per parameter the calibration holds beyond its constraint set, ``{"name",
        "value", "truth", "miss_px"}``: the held value, the true one (mapped free) and
        the largest pixel miss of the model's best camera with that value held.
    held_miss_px : float
        The same with every such parameter held at once (``residual_px`` without any).
    precision_px : float or None
        The calibration's largest 1-sigma of a predicted pixel over the grid
        (:func:`camera_sigma_px`); None without sigmas.
    """

    values: dict
    rotation: np.ndarray
    residual_px: float
    camera_max_px: float
    camera_median_px: float
    region: str
    held: tuple[dict, ...] = ()
    held_miss_px: float = 0.0
    precision_px: float | None = None


def pixel_geometry(d: dict) -> tuple[float, np.ndarray] | None:
    """``(F, C)`` in px of a calibration.json (``focal_px``, ``centre``) or a truth file
    (``focal_px``, ``centre_px``); None without pixel geometry."""
    f = d.get("focal_px")
    c = d.get("centre", d.get("centre_px"))
    if f is None or c is None:
        return None
    try:
        f = float(f)
        c = np.asarray(c, dtype=float).reshape(2)
    except (TypeError, ValueError):
        return None
    if not (np.isfinite(f) and f > 0 and np.all(np.isfinite(c))):
        return None
    return f, c


def needs_mapping(cal: dict, truth: dict) -> bool:
    """Whether both are in pixels and their ``F`` or ``C`` differ."""
    a, b = pixel_geometry(cal), pixel_geometry(truth)
    if a is None or b is None:
        return False
    return (abs(a[0] - b[0]) > SAME_GEOMETRY * b[0]
            or bool(np.any(np.abs(a[1] - b[1]) > SAME_GEOMETRY * b[0])))


def _chain(distortion: str, order, where: str):
    if distortion == "brown-conrady":
        from ..instruments.brown_conrady import camera_chain

        return camera_chain()
    if distortion in (None, "polynomial"):
        from ..instruments.shuster_lopes import sensor_chain

        try:
            return sensor_chain(int(order))
        except (TypeError, ValueError):
            raise InputError(f"{where}: no distortion order to rebuild the model") from None
    raise InputError(f"{where}: unknown distortion model {distortion!r}")


def _grid(truth: dict, cal: dict, f_t: float, c_t: np.ndarray) -> tuple[np.ndarray, str]:
    """A priori focal-plane points over the detector (the truth's, else the calibration's
    star positions' bounding box, else the truth's field)."""
    size = truth.get("detector_px") or cal.get("detector_px")
    n = GRID_POINTS
    if size is not None:
        w, h = (float(v) for v in size)
        u, v = np.meshgrid(np.linspace(0.0, w - 1.0, n), np.linspace(0.0, h - 1.0, n))
        region = f"the {w:g} x {h:g} px detector"
    else:
        res = [r for r in cal.get("residuals") or [] if isinstance(r, dict)]
        xs = [float(r["x"]) for r in res if isinstance(r.get("x"), int | float)]
        ys = [float(r["y"]) for r in res if isinstance(r.get("y"), int | float)]
        if len(xs) >= 3 and cal.get("units") == "px":
            u, v = np.meshgrid(np.linspace(min(xs), max(xs), n), np.linspace(min(ys), max(ys), n))
            region = "the box of the calibrated star positions"
        else:
            fov = truth.get("fov_deg")
            if not isinstance(fov, int | float) or not 0 < fov < 170:
                raise InputError("the truth has neither 'detector_px' nor 'fov_deg': cannot "
                                 "tell where to compare the two pixel geometries")
            half = np.tan(np.radians(fov) / 2.0) / np.sqrt(2.0) * f_t
            u, v = np.meshgrid(np.linspace(-half, half, n) + c_t[0],
                               np.linspace(-half, half, n) + c_t[1])
            region = f"the square inside the truth's {fov:g}-degree field"
    pix = np.stack([u.ravel(), v.ravel()], axis=1)
    return (pix - c_t) / f_t, region


def _status(cal: dict, names: tuple[str, ...]) -> dict[str, str]:
    """``free``, ``fixed`` or ``tied`` of every name in the calibration (theta free when
    the calibration does not list it: an estimated attitude; other names it lacks are
    beyond its model and held at 0)."""
    params = cal.get("parameters") or {}
    status = {}
    for n in names:
        e = params.get(n)
        if isinstance(e, dict):
            status[n] = "fixed" if e.get("fixed") else "tied" if e.get("tied") else "free"
        else:
            status[n] = "free" if n in THETA else "fixed"
    return status


def structural(cal: dict) -> set[str]:
    """The held parameters that are part of the model's definition, not a claim about the
    camera: the polynomial constraint set's fixed values (shuster-lopes ``a00 = b00 = 0``,
    eq 26, which only remove the rotations' null space). Every other held value -- ``--fix``,
    ``--calibration EARLIER``, a Brown-Conrady principal point held at ``--centre`` -- is a
    claim the truth can refute."""
    cs = cal.get("constraints")
    if cal.get("distortion", "polynomial") not in (None, "polynomial") or not isinstance(
            cs, dict) or not isinstance(cs.get("fixed"), dict):
        return set()
    return {str(n) for n in cs["fixed"]}


def _structure(cal: dict, names: tuple[str, ...], held: set[str] | None = None):
    """``p = p0 + T q``: the calibration's ties over the chain's names, with ``held`` (by
    default every parameter the calibration holds) at the calibration's values and every
    other fixed parameter of the calibration free."""
    params = cal.get("parameters") or {}
    ties = ((cal.get("constraints") or {}).get("ties") or {}) if isinstance(
        cal.get("constraints"), dict) else {}
    status = _status(cal, names)
    if held is not None:
        status = {n: "fixed" if st == "fixed" and (n in held or n not in params)
                  else "free" if st == "fixed" else st for n, st in status.items()}
    free = [n for n in names if status[n] == "free"]
    p0 = np.array([float(params[n]["value"]) if status[n] == "fixed" and n in params else 0.0
                   for n in names])
    t = np.zeros((len(names), len(free)))
    for i, n in enumerate(names):
        if status[n] == "free":
            t[i, free.index(n)] = 1.0
    for i, n in enumerate(names):
        if status[n] != "tied":
            continue
        tie = ties.get(n)
        if not isinstance(tie, dict):
            raise InputError(f"calibration: {n} is tied but 'constraints.ties' does not say how")
        p0[i] = float(tie.get("offset", 0.0))
        for other, coef in (tie.get("terms") or {}).items():
            if other in free:
                t[i, free.index(other)] += float(coef)
            elif other in names:
                p0[i] += float(coef) * p0[names.index(other)]
    return free, p0, t


def _reproduce(chain, x, target, cal, names, held, start: dict, f_c: float
               ) -> tuple[np.ndarray, float]:
    """The parameters of ``chain`` (``held`` at the calibration's values) nearest ``target``
    over ``x`` by Gauss-Newton on the chain's analytic Jacobian (eqs 55-60), and the
    largest pixel miss."""
    free, p0, t = _structure(cal, names, held)
    q = np.array([float(start.get(n, 0.0)) for n in free])
    for _ in range(50):
        p = p0 + t @ q
        ev = chain.evaluate(x, p, jacobians=True, input_jacobian=False)
        r = (ev.y - target).reshape(-1)
        jac = (ev.dy_dp @ t).reshape(len(r), len(free))
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        q = q + step
        if np.max(np.abs(step), initial=0.0) < 1e-15:
            break
    p = p0 + t @ q
    miss = f_c * np.linalg.norm(chain.evaluate(x, p, jacobians=False).y - target, axis=1)
    return p, float(np.max(miss))


def camera_sigma_px(cal: dict, chain, x: np.ndarray, names: tuple[str, ...],
                    p_cal: np.ndarray, f_c: float) -> float | None:
    """The calibration's own precision in pixels: the largest 1-sigma of its predicted
    pixel, ``F sqrt(J C J^T)`` per axis over ``x``, with ``C`` the covariance of its
    estimated parameters (``sigma`` and ``correlation`` of calibration.json; uncorrelated
    when it has no correlation matrix) and ``J`` the chain's analytic Jacobian through the
    ties. None without sigmas."""
    params = cal.get("parameters") or {}
    free, _, t = _structure(cal, names)
    keep = [i for i, n in enumerate(free) if isinstance(params.get(n), dict)
            and isinstance(params[n].get("sigma"), int | float) and params[n]["sigma"] > 0]
    if not keep:
        return None
    est = [free[i] for i in keep]
    sig = np.array([float(params[n]["sigma"]) for n in est])
    corr = np.eye(len(est))
    c = cal.get("correlation")
    cn = list(c.get("names", [])) if isinstance(c, dict) else []
    if cn and all(n in cn for n in est):
        m = np.asarray(c.get("matrix"), dtype=float)
        if m.shape == (len(cn), len(cn)) and np.all(np.isfinite(m)):
            idx = [cn.index(n) for n in est]
            corr = m[np.ix_(idx, idx)]
    cov = corr * np.outer(sig, sig)
    ev = chain.evaluate(x, p_cal, jacobians=True, input_jacobian=False)
    jac = ev.dy_dp @ t[:, keep]  # (points, 2, estimated)
    var = np.einsum("pak,kl,pal->pa", jac, cov, jac)
    return float(f_c * np.sqrt(np.max(np.clip(var, 0.0, None))))


def map_truth(cal: dict, truth: dict) -> MappedTruth:
    """The true camera in the terms of the calibration's ``F``, ``C`` and model.

    Parameters
    ----------
    cal : dict
        A focal-plane ``calibration.json`` in pixels.
    truth : dict
        Its truth file (``alignest simulate-starlist``), in pixels.

    Returns
    -------
    MappedTruth

    Raises
    ------
    InputError
        Either file lacks the pixel geometry or the model description.
    """
    from ..geometry.rotations import rotation_matrix

    gc, gt = pixel_geometry(cal), pixel_geometry(truth)
    if gc is None or gt is None:
        raise InputError("both the calibration and the truth need focal_px and centre to be "
                         "mapped")
    (f_c, c_c), (f_t, c_t) = gc, gt
    chain_c = _chain(cal.get("distortion", "polynomial"), cal.get("order"), "calibration")
    chain_t = _chain(truth.get("distortion_model", "polynomial"), truth.get("order"), "truth")
    tv = truth.get("parameters") or {}
    p_t = np.array([float(tv.get(n, 0.0)) for n in chain_t.param_names])
    x, region = _grid(truth, cal, f_t, c_t)
    u_true = c_t + f_t * chain_t.evaluate(x, p_t, jacobians=False).y
    target = (u_true - c_c) / f_c

    names = tuple(chain_c.param_names)
    params = cal.get("parameters") or {}
    gauge = structural(cal)
    start = {n: tv.get(n, 0.0) for n in names}
    p, residual = _reproduce(chain_c, x, target, cal, names, gauge, start, f_c)
    values = dict(zip(names, (float(v) for v in p), strict=True))
    status = _status(cal, names)
    claims = [n for n in names if status[n] == "fixed" and n in params and n not in gauge]
    held = []
    for n in claims:
        value = float(params[n]["value"])
        if value == values[n]:
            miss = residual
        else:
            miss = _reproduce(chain_c, x, target, cal, names, gauge | {n}, values, f_c)[1]
        held.append({"name": n, "value": value, "truth": values[n], "miss_px": miss})
    if len(claims) > 1:
        held_miss = _reproduce(chain_c, x, target, cal, names, gauge | set(claims), values,
                               f_c)[1]
    else:
        held_miss = held[0]["miss_px"] if held else residual
    theta_t = np.array([float(tv.get(n, 0.0)) for n in THETA])
    rotation = rotation_matrix(np.array([values[n] for n in THETA])) @ rotation_matrix(
        theta_t).T

    p_cal = np.array([float(params[n]["value"]) if isinstance(params.get(n), dict)
                      else values[n] for n in names])  # theta' with an estimated attitude
    u_cal = c_c + f_c * chain_c.evaluate(x, p_cal, jacobians=False).y
    d = np.linalg.norm(u_cal - u_true, axis=1)
    precision = camera_sigma_px(cal, chain_c, x, names, p_cal, f_c)
    return MappedTruth(values, rotation, residual, float(np.max(d)), float(np.median(d)),
                       region, tuple(held), held_miss, precision)

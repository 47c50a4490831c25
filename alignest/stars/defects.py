"""Deliberate models of published catalogue defects, for exact reproductions.

**These functions are wrong on purpose.** They reproduce errors made in a
published setup so that its printed numbers can be recomputed and the effect of
the error measured; a calibration must never use them (``alignest calibrate``
does only with ``--replica-paper``).

PAPER DEFECT (a) of Eichstädt (2016): negative declinations
-----------------------------------------------------------
The catalogue positions behind Eichstädt's Appendix A read a sexagesimal
declination ``-DD MM SS`` as ``-DD + MM/60 + SS/3600``: the minus sign is
attached to the degrees only, so the minutes and seconds are *added* to a
negative number instead of subtracted. With ``|dec| = D + f`` (``D`` whole
degrees, ``0 <= f < 1`` the fraction of a degree) the defective value is

    dec' = dec                       for dec >= 0,
    dec' = -D + f = dec + 2 f        for dec < 0.                       (D1)

Alphard (HR 3748, HIP 46390) at -8.6587 deg becomes -7.3414 deg; a star at
-0.5 deg (``-00 30 00``, whose degrees read as ``-0 = 0``) becomes +0.5 deg, which
is again (D1). The stars moved are those with a negative declination, by
``2 f`` degrees (up to 2 deg). In Appendix A, 8 of the 10 discarded rows are
such stars.

Eichstädt's catalogue was the BSC5, whose declinations are given to whole
arcseconds at epoch J2000.0, and no proper motion was applied. The replica
uses Hipparcos positions propagated to epoch 2000.0 instead (no BSC file
needed; the BSC rounding to 1 arcsec is below 0.01 px for JunoCam) and applies
(D1) to the exact value: this reproduces the printed predictions to a few
thousandths of a pixel.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_finite_array
from .catalog import Catalog, radec_to_unit

__all__ = ["DEFECT_A", "defective_declination", "replica_unit_vectors", "REPLICA_EPOCH"]

DEFECT_A = ("PAPER DEFECT (a): negative declinations parsed as degrees + minutes/60 + "
            "seconds/3600 with only the degrees negative (Eichstaedt 2016), positions at "
            "epoch 2000.0 without proper motion")
"""One-line label of defect (a), used in reports."""

REPLICA_EPOCH = 2000.0
"""Epoch (Julian year) of the paper's catalogue positions (BSC5, J2000.0), no proper motion."""


def defective_declination(dec_rad: ArrayLike) -> np.ndarray:
    """PAPER DEFECT (a): the declination as the paper's parser read it, eq (D1).

    Parameters
    ----------
    dec_rad : array_like
        True declinations, rad.

    Returns
    -------
    ndarray
        ``dec`` where ``dec >= 0``; ``-D + f`` (in degrees, returned in rad) where
        ``dec < 0``, with ``|dec| = D + f`` in degrees, ``D`` an integer.

    Examples
    --------
    >>> import numpy as np
    >>> round(float(np.degrees(defective_declination(np.radians(-8.6587)))), 4)
    -7.3413
    """
    dec = as_finite_array(dec_rad, "dec_rad")
    deg = np.degrees(dec)
    mag = np.abs(deg)
    whole = np.floor(mag)
    frac = mag - whole
    return np.radians(np.where(deg < 0.0, -whole + frac, deg))


def replica_unit_vectors(catalog: Catalog, indices: ArrayLike | None = None) -> np.ndarray:
    """PAPER DEFECT (a): the directions Eichstädt's setup used for catalog stars.

    Positions propagated to epoch 2000.0 (the BSC's J2000.0; no proper motion
    beyond that epoch, no aberration), then the declination replaced by
    :func:`defective_declination`.

    Parameters
    ----------
    catalog : Catalog
        Usually Hipparcos (``load_catalog("hipparcos")``); a BSC5 catalog is at
        2000.0 already.
    indices : array_like of int, optional
        Catalog rows (default all).

    Returns
    -------
    ndarray, shape (n, 3)
        Unit vectors (ICRS axes) with the defect applied.
    """
    ra, dec = catalog.radec(REPLICA_EPOCH, indices=indices)
    return radec_to_unit(ra, defective_declination(dec))

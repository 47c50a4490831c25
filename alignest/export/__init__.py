"""Exports of a calibration to the formats other tools read.

* :mod:`alignest.export.spice`: JunoCam SPICE instrument-kernel keywords
  (``INS-615nn_FOCAL_LENGTH``, ``_PIXEL_SIZE``, ``_DISTORTION_K1/K2/X/Y``) and a
  reader of SPICE text-kernel assignments; ``junocam_swaths_ik_keywords`` for a
  joint calibration of several swaths (one block per filter).
* :mod:`alignest.export.sip`: FITS WCS ``TAN-SIP`` headers for the polynomial
  focal-plane model and for one JunoCam framelet, with the list of what the
  header cannot represent.

Conventions, conversions and tolerances: ``docs/exports.md``.
"""

from .sip import DEFAULT_ATTITUDE, SipExport, SipNote, junocam_sip_header, sip_header
from .spice import (
    NAIF_IDS,
    NAIF_PIXEL_SIZE_MM,
    format_kernel_value,
    junocam_ik_keywords,
    junocam_params_from_ik,
    junocam_swaths_ik_keywords,
    read_ik_keywords,
)

__all__ = [
    "DEFAULT_ATTITUDE",
    "NAIF_IDS",
    "NAIF_PIXEL_SIZE_MM",
    "format_kernel_value",
    "junocam_ik_keywords",
    "junocam_params_from_ik",
    "junocam_swaths_ik_keywords",
    "read_ik_keywords",
    "SipExport",
    "SipNote",
    "junocam_sip_header",
    "sip_header",
]

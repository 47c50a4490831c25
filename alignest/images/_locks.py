"""The lock of the process's warning filters, for images extracted in threads.

``warnings.catch_warnings`` saves and restores the process-wide filter list (Python
3.11-3.13): two threads inside it at once can leave the filters changed for good (a
warning silenced for the rest of the process, or one shown that should not be) and
record each other's warnings. photutils's ``Background2D`` uses it internally, and so
do the FITS reader and the background here; each holds :data:`WARNING_FILTERS` while
inside, so that :func:`alignest.images.extract_images` can run images in threads.
"""

from __future__ import annotations

import threading

WARNING_FILTERS = threading.RLock()
"""Held around every ``catch_warnings`` block of the image code that threads run."""

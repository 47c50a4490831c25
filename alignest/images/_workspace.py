"""Full-size scratch arrays reused from one image to the next.

On a virtual machine a fresh array costs a page fault per 4 kB page when it is first
written: about 5 ms for a 1024 x 768 float32 map on the shared 2-core machine, against
0.3 ms to write memory already mapped, and the allocator returns large freed blocks to
the system between images. The extraction of one image makes about ten such arrays
(background level and noise, residual, filtered image, threshold mask, labels), 8-9 ms
of its ~36 ms of CPU on the ESA images. :func:`alignest.images.extract_images` gives
each of its threads one :class:`Workspace`, so that the next image of the same size
writes into the same memory. Nothing returned to a caller refers to these arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Workspace", "scratch"]


class Workspace:
    """Named scratch arrays, each kept while the next request has its shape and type."""

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    def array(self, name: str, shape: tuple[int, ...], dtype) -> np.ndarray:
        """An uninitialised array ``name`` of ``shape`` and ``dtype`` (the same memory as
        the last request of that name when shape and type agree)."""
        dtype = np.dtype(dtype)
        shape = tuple(int(s) for s in shape)
        a = self._arrays.get(name)
        if a is None or a.shape != shape or a.dtype != dtype:
            a = np.empty(shape, dtype=dtype)
            self._arrays[name] = a
        return a


def scratch(workspace: Workspace | None, name: str, shape, dtype) -> np.ndarray:
    """``workspace.array(name, shape, dtype)``, or a new array without a workspace."""
    if workspace is None:
        return np.empty(shape, dtype=dtype)
    return workspace.array(name, shape, dtype)

"""Sub-commands of the ``alignest`` command line, one module each.

Each module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``. :mod:`alignest.cli` discovers them from ``COMMANDS``.
"""

COMMANDS = ("observability", "randomwalk", "run", "reproduce", "calibrate", "extract",
            "simulate-starlist", "simulate-swath", "identify", "compare")

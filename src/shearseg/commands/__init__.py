"""Subcommands of the ``shearseg`` command, one module each (discovered by :mod:`shearseg.cli`).

A command module is thin: it parses options, calls the public API and writes results. It defines
``NAME``, ``HELP``, ``ORDER``, optionally ``DESCRIPTION`` and ``EXAMPLES``,
``add_arguments(parser)``
and ``run(args) -> int``. Heavy imports go inside ``run`` so that ``shearseg --help`` stays fast.
"""

"""The options of the demos, the same from a shell and inside a notebook kernel (the docs build).

Every demo takes ``[output folder] [--quick]``. Run as a script, :func:`demo_options` parses
the command line. Executed as a notebook (the documentation runs ``demos/demo_*.py`` through
Jupytext in a Jupyter kernel, whose ``sys.argv`` belongs to the kernel), it parses the
environment variable ``DOLFINX_PDCUF_DEMO_ARGS`` instead (for example ``"--quick"``).
Without an output folder a demo writes to ``<root>/<demo name>``, where ``<root>`` is
``DOLFINX_PDCUF_DEMO_OUTPUT`` if set, else ``output`` in the working directory.

:func:`show_figures` displays saved PNGs in the notebook and does nothing in a shell.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from collections.abc import Callable
from pathlib import Path

__all__ = ["ARGS_VARIABLE", "OUTPUT_VARIABLE", "demo_options", "in_notebook", "show_figures"]

#: Environment variable holding a demo's arguments when it runs in a notebook kernel.
ARGS_VARIABLE = "DOLFINX_PDCUF_DEMO_ARGS"
#: Environment variable naming the folder a demo's default output folder goes into.
OUTPUT_VARIABLE = "DOLFINX_PDCUF_DEMO_OUTPUT"


def in_notebook() -> bool:
    """True when this code runs in an IPython kernel or shell (IPython is already imported)."""
    ipython = sys.modules.get("IPython")
    return ipython is not None and ipython.get_ipython() is not None


def demo_options(
    name: str,
    description: str,
    quick_help: str = "a smaller, faster variant (the tests and the docs run it)",
    argv: list[str] | None = None,
    extra: Callable[[argparse.ArgumentParser], None] | None = None,
) -> argparse.Namespace:
    """Parse a demo's options and create its output folder.

    Args:
        name: The demo's name (``"demo_cantilever"``): the default output folder's name.
        description: One line for ``--help``.
        quick_help: What ``--quick`` changes in this demo.
        argv: The arguments to parse; by default ``sys.argv[1:]`` in a script and
            ``shlex.split($DOLFINX_PDCUF_DEMO_ARGS)`` in a notebook.
        extra: Adds the demo's own options to the parser (``parser.add_argument(...)``).

    Returns:
        The namespace with ``out`` (a :class:`~pathlib.Path`, created) and ``quick`` (bool).
    """
    root = Path(os.environ.get(OUTPUT_VARIABLE) or "output")
    parser = argparse.ArgumentParser(prog=f"python demos/{name}.py", description=description)
    parser.add_argument(
        "out",
        nargs="?",
        type=Path,
        default=root / name,
        help=f"output folder (default: {root / name}; the root is ${OUTPUT_VARIABLE} if set)",
    )
    parser.add_argument("--quick", action="store_true", help=quick_help)
    if extra is not None:
        extra(parser)
    if argv is None:
        argv = shlex.split(os.environ.get(ARGS_VARIABLE, "")) if in_notebook() else sys.argv[1:]
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    return args


def show_figures(*paths: str | os.PathLike[str]) -> None:
    """Display the PNG files that exist among ``paths`` in a notebook; nothing in a shell."""
    if not in_notebook():
        return
    from IPython.display import Image, display

    for path in map(Path, paths):
        if path.is_file():
            display(Image(filename=str(path)))

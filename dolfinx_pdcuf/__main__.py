"""``python -m dolfinx_pdcuf SCENE [options]``: see :mod:`dolfinx_pdcuf.cli`."""

from __future__ import annotations

import sys

from dolfinx_pdcuf.cli import main

sys.exit(main())

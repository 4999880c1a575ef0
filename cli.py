"""``python cli.py VERB ...`` in a source checkout: a shim over :func:`codegen.cli.main`.

The command line lives in :mod:`codegen.cli`; installed, it is the console script
``nhcodegen`` or ``python -m codegen``. Nothing here is installed.
"""

from codegen.cli import main

__all__ = ["main"]

if __name__ == "__main__":
    raise SystemExit(main())

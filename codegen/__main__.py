"""``python -m codegen VERB ...``: the ``nhcodegen`` command line (:mod:`codegen.cli`)."""

from codegen.cli import main

if __name__ == "__main__":
    raise SystemExit(main())

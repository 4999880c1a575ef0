# For type checkers in place only (never shipped): each package's ``_rules.py`` is a copy
# of the rule book codegen/rules.py.
from codegen.rules import *  # noqa: F403

"""Build and install: compile the C of a package, install it with a lock and a swap."""

from codegen.build.compile import BuildOptions, compile_library
from codegen.build.install import check_target, install, lock, swap

__all__ = ["BuildOptions", "check_target", "compile_library", "install", "lock", "swap"]

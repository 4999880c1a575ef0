"""Issue 28 §3, the C library: ``make install PREFIX=…`` (and ``cmake --install``) put the
header, a static and a shared library, a pkg-config file and a CMake package config into
the prefix; a tiny consumer builds against it with pkg-config and with CMake's
``find_package(unicycle_controller)`` and computes the same τ as the Python controller."""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen.tools.simulate import import_package

MAKE, CMAKE, PKG_CONFIG, CC = (shutil.which(t) for t in ("make", "cmake", "pkg-config", "cc"))
FILES = ("unicycle_controller.c", "unicycle_controller.h", "main.c", "Makefile",
         "CMakeLists.txt", "unicycle_controller.pc", "unicycle_controllerConfig.cmake")
INSTALLED = ("include/unicycle_controller.h", "lib/libunicycle_controller.a",
             "lib/libunicycle_controller.so", "lib/pkgconfig/unicycle_controller.pc",
             "lib/cmake/unicycle_controller/unicycle_controllerConfig.cmake")
Q, V = (0.3, -0.2, 0.4), (0.1, 0.05)

APP = r"""
#include <stdio.h>
#include "unicycle_controller.h"
int main(void) {
  unicycle_controller_t c;
  const unicycle_real q[3] = {0.3, -0.2, 0.4}, v[2] = {0.1, 0.05};
  unicycle_real tau[2];
  unicycle_controller_init(&c);
  if (unicycle_controller_step(&c, 0.0, q, v, 0.001, tau) != UNICYCLE_STEP_OK) return 1;
  printf("%.17g %.17g\n", tau[0], tau[1]);
  return 0;
}
"""

CONSUMER = """cmake_minimum_required(VERSION 3.10)
project(consumer C)
find_package(unicycle_controller REQUIRED)
add_executable(app_static app.c)
target_link_libraries(app_static PRIVATE unicycle_controller::unicycle_controller)
add_executable(app_shared app.c)
target_link_libraries(app_shared PRIVATE unicycle_controller::shared)
"""


def _run(cmd, cwd, env=None):
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, f"{cmd}: {res.stdout}\n{res.stderr}"
    return res


@pytest.fixture(scope="module")
def tau_python(shared_package):
    pkg = import_package(shared_package("unicycle"))
    return pkg.Controller().step(0.0, np.array(Q), np.array(V), 1e-3)


def _source(shared_package, tmp_path) -> Path:
    d, src = shared_package("unicycle"), tmp_path / "src"
    src.mkdir()
    for f in FILES:
        shutil.copy(d / f, src / f)
    (tmp_path / "app").mkdir()
    (tmp_path / "app" / "app.c").write_text(APP)
    (tmp_path / "app" / "CMakeLists.txt").write_text(CONSUMER)
    return src


def _tau(out: str) -> list[float]:
    return [float(x) for x in out.split()]


def _consumers(tmp_path, prefix, tau_python):
    """The app built with pkg-config (shared and static) and with find_package (both)."""
    app = tmp_path / "app"
    env = {**os.environ, "PKG_CONFIG_PATH": str(prefix / "lib" / "pkgconfig"),
           "LD_LIBRARY_PATH": str(prefix / "lib")}
    flags = _run([PKG_CONFIG, "--cflags", "--libs", "unicycle_controller"], app, env).stdout
    assert f"-I{prefix}/include" in flags.replace("/lib/pkgconfig/../..", "")
    _run([CC, "app.c", "-o", "app_pc", *flags.split()], app, env)
    static = _run([PKG_CONFIG, "--static", "--libs", "unicycle_controller"], app, env).stdout
    assert "-lm" in static.split()
    _run([CC, "app.c", "-o", "app_pc_static", "-I", str(prefix / "include"),
          str(prefix / "lib" / "libunicycle_controller.a"), "-lm"], app, env)
    build = tmp_path / "app_build"
    _run([CMAKE, "-S", str(app), "-B", str(build), f"-DCMAKE_PREFIX_PATH={prefix}"], tmp_path)
    _run([CMAKE, "--build", str(build)], tmp_path)
    for exe in (app / "app_pc", app / "app_pc_static", build / "app_static",
                build / "app_shared"):
        got = _tau(_run([str(exe)], app, env).stdout)
        np.testing.assert_allclose(got, tau_python, rtol=1e-12, atol=1e-15, err_msg=str(exe))
    ldd = _run(["ldd", str(app / "app_pc")], app, env).stdout
    assert "libunicycle_controller.so" in ldd  # pkg-config's default: the shared library


def test_make_install_honours_prefix_and_consumers_build(shared_package, tmp_path,
                                                         tau_python):
    assert MAKE and CMAKE and PKG_CONFIG and CC, "make, cmake, pkg-config and cc are needed"
    src = _source(shared_package, tmp_path)
    prefix = tmp_path / "prefix"
    _run([MAKE, "install", f"PREFIX={prefix}"], src)
    for rel in INSTALLED:
        assert (prefix / rel).is_file(), rel
    _consumers(tmp_path, prefix, tau_python)


def test_cmake_install_gives_the_same_layout(shared_package, tmp_path, tau_python):
    assert CMAKE and PKG_CONFIG and CC, "cmake, pkg-config and cc are needed"
    src = _source(shared_package, tmp_path)
    build, prefix = tmp_path / "build", tmp_path / "cmake_prefix"
    _run([CMAKE, "-S", str(src), "-B", str(build)], tmp_path)
    _run([CMAKE, "--build", str(build)], tmp_path)
    _run([CMAKE, "--install", str(build), "--prefix", str(prefix)], tmp_path)
    for rel in INSTALLED:
        assert (prefix / rel).is_file(), rel
    _consumers(tmp_path, prefix, tau_python)

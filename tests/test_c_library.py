"""The standalone C as a library a firmware engineer drops in: warning-free under strict
flags (C99 and C++), only the public API exported, named parameter indices, and a Makefile
and a CMakeLists.txt that build the static library and the example."""

import re
import shutil
import subprocess

import pytest

from codegen.tools.simulate import import_package

pytestmark = pytest.mark.slow  # compiles and links the C library

CC, CXX, NM, MAKE, CMAKE = (shutil.which(t) for t in ("cc", "c++", "nm", "make", "cmake"))
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-Wmissing-prototypes"]


def _run(cmd, cwd):
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, f"{' '.join(map(str, cmd))}\n{res.stdout}\n{res.stderr}"
    return res


@pytest.mark.parametrize("name, exported", [
    ("unicycle", {"init", "step", "step_ref", "set_goal", "check", "rule", "rule_id"}),
    ("knife_edge", {"init", "step", "check", "rule", "rule_id"})])
def test_strict_flags_and_only_the_public_api(shared_package, tmp_path, name, exported):
    assert CC and CXX and NM, "cc, c++ and nm are needed"
    d = shared_package(name)
    src = d / f"{name}_controller.c"
    res = _run([CC, *STRICT, "-c", str(src), "-o", str(tmp_path / "c.o")], tmp_path)
    assert res.stderr == ""
    res = _run([CXX, "-x", "c++", "-Wall", "-Wextra", "-Werror", "-c", str(src), "-o",
                str(tmp_path / "cpp.o")], tmp_path)
    assert res.stderr == ""
    syms = _run([NM, "-g", "--defined-only", str(tmp_path / "c.o")], tmp_path).stdout
    names = {ln.split()[-1] for ln in syms.splitlines() if ln.strip()}
    assert names == {f"{name}_controller_{s}" for s in exported}, names


def test_parameter_indices_are_named_like_p(shared_package):
    pkg = import_package(shared_package("unicycle"))
    header = (shared_package("unicycle") / "unicycle_controller.h").read_text()
    got = dict(re.findall(r"UNICYCLE_P_(\w+) = (\d+)", header))
    assert {k: int(v) for k, v in got.items()} == {nm: i for i, nm in enumerate(pkg.P_NAMES)}


def test_makefile_and_cmake_build_the_library_and_example(shared_package, tmp_path):
    assert MAKE and CMAKE, "make and cmake are needed"
    d = shared_package("unicycle")
    src = tmp_path / "src"
    src.mkdir()
    for f in ("unicycle_controller.c", "unicycle_controller.h", "main.c", "Makefile",
              "CMakeLists.txt"):
        shutil.copy(d / f, src / f)
    _run([MAKE, "CFLAGS=" + " ".join(STRICT + ["-O2"])], src)
    assert (src / "libunicycle_controller.a").is_file()
    want = _run([str(src / "unicycle_example")], src).stdout
    assert len(want.splitlines()) > 3
    build = tmp_path / "build"
    _run([CMAKE, "-S", str(src), "-B", str(build), "-DCMAKE_C_FLAGS=-Wall -Wextra -pedantic "
          "-Werror"], tmp_path)
    _run([CMAKE, "--build", str(build)], tmp_path)
    assert _run([str(build / "unicycle_example")], build).stdout == want

"""The float build of the standalone C controller for a Cortex-M4F (issue 30 §1): compiles
with Debian's ``arm-none-eabi-gcc`` and newlib, calls no software double helper
(``__aeabi_d*``) and nothing beyond libm's float functions and the two string.h functions of
the p check (memcmp, memcpy: GCC needs those on any target); prints the object's text,
data and bss (``arm-none-eabi-size``) and the stack of ``NAME_controller_step``
(``-fstack-usage``) for the unicycle, the car and unicycle_trailer.

    apt-get install -y gcc-arm-none-eabi libnewlib-arm-none-eabi
    python bench/cortex_m.py     # prints the table, writes bench/results/cortex_m.json

Not a CI test (the toolchain is not assumed); tests/test_c_float_math.py checks the same
symbols on the host.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

MODELS = ("unicycle", "car", "unicycle_trailer")
GCC, NM, SIZE = (shutil.which(f"arm-none-eabi-{t}") for t in ("gcc", "nm", "size"))
CPU = ["-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb", "-O2"]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-Wdouble-promotion",
          "-fsingle-precision-constant"]
#: what the object may call beyond libm's float functions (the saved copy of p)
STRING_H = {"memcmp", "memcpy"}


def build(path: Path, name: str, tmp: Path) -> dict:
    """The float object of ``name``'s controller for the M4F, checked, and its figures."""
    obj = tmp / f"{name}_controller.o"
    res = subprocess.run([GCC, *CPU, *STRICT, f"-D{name.upper()}_REAL=float", "-fstack-usage",
                          "-c", str(path / f"{name}_controller.c"), "-o", str(obj)],
                         capture_output=True, text=True, cwd=tmp)
    if res.returncode != 0 or res.stderr:
        raise SystemExit(f"{name}: the float build is not clean:\n{res.stderr}")
    nm = subprocess.run([NM, str(obj)], capture_output=True, text=True, check=True).stdout
    undefined = sorted(ln.split()[-1] for ln in nm.splitlines() if ln.split()[0] == "U")
    helpers = [s for s in undefined if s.startswith("__aeabi_d")]
    libm = [s for s in undefined if s not in STRING_H]
    # libm's float functions end in f (sinf, cosf, sqrtf, ...); a double one would not
    if helpers or any(not s.endswith("f") for s in libm):
        raise SystemExit(f"{name}: double arithmetic left: {undefined}")
    size = subprocess.run([SIZE, str(obj)], capture_output=True, text=True, check=True)
    text, data, bss = (int(v) for v in size.stdout.splitlines()[1].split()[:3])
    su = (tmp / f"{name}_controller.su").read_text()
    stack = next(int(ln.split("\t")[1]) for ln in su.splitlines()
                 if ln.split("\t")[0].endswith(f":{name}_controller_step"))
    return {"text": text, "data": data, "bss": bss, "step_stack_bytes": stack,
            "calls": undefined}


def main() -> None:
    if not (GCC and NM and SIZE):
        raise SystemExit("arm-none-eabi-gcc is not installed (apt-get install -y "
                         "gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from codegen.build.compile import BuildOptions
    from codegen.pipeline import GenerateConfig, generate

    out, tmp = Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp())
    version = subprocess.run([GCC, "-dumpversion"], capture_output=True, text=True).stdout
    results: dict = {"gcc": version.strip(), "flags": CPU + STRICT}
    print(f"arm-none-eabi-gcc {version.strip()} {' '.join(CPU)}")
    print(f"{'model':<18}{'text':>7}{'data':>6}{'bss':>5}{'step stack':>12}  calls")
    for name in MODELS:
        path = generate(name, GenerateConfig(out=out, build=BuildOptions(compile=False))).path
        r = results[name] = build(path, name, tmp)
        print(f"{name:<18}{r['text']:>7}{r['data']:>6}{r['bss']:>5}{r['step_stack_bytes']:>12}"
              f"  {' '.join(r['calls'])}")
    dest = Path(__file__).resolve().parent / "results" / "cortex_m.json"
    dest.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {dest}")


if __name__ == "__main__":
    main()

"""The C backend: a standalone controller (``NAME_controller.c/.h``, ``main.c``), plain
C99 with libm only, from the catalogue's fused ``step``."""

from __future__ import annotations

import casadi as ca

from codegen.backends.common import PackageInput, casadi_c, environment, header

#: the backend's folder under ``templates/``
TEMPLATES = "c"


def render(inp: PackageInput) -> dict[str, str]:
    """The controller's header and source and an example ``main.c``."""
    spec, name, cm = inp.spec, inp.name, inp.model
    step = inp.catalogue.functions["step"]
    # its own copy of the step under another C name, so that it links next to
    # NAME_functions.c in one program
    ins = step.sx_in()
    c_step = ca.Function(f"{name}_controller_eval", ins, step.call(ins), step.name_in(),
                         step.name_out())
    ctx = dict(
        header_c=header(spec, "//"), name=name, n=cm.n, m=cm.m, r=cm.r, p_theta=cm.p_theta,
        n_params=cm.n_params, p_default=inp.law.defaults, p_names=inp.law.parameter_names,
        theta_hat0=inp.metadata["theta_hat0"], guard=f"{name.upper()}_CONTROLLER_H",
        sz_arg=step.sz_arg(), sz_res=step.sz_res(), sz_iw=step.sz_iw(), sz_w=step.sz_w(),
        c_step=c_step.name(), casadi_step_c=casadi_c([c_step], f"{name}_controller.c"))
    env = environment()
    return {f"{name}_controller.h": env.get_template(f"{TEMPLATES}/controller.h.j2").render(**ctx),
            f"{name}_controller.c": env.get_template(f"{TEMPLATES}/controller.c.j2").render(**ctx),
            "main.c": env.get_template(f"{TEMPLATES}/main.c.j2").render(**ctx)}

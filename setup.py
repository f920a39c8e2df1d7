"""The compiled parts of ccgmpc, built when a C compiler is present: the active-set polish
and the dense interior-point solver.

Everything else is configured in pyproject.toml.  Both extensions are optional: without a
compiler the install succeeds, ``ccgmpc.runtime.polish`` uses its numpy engine and the
controller solves with Clarabel.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            f"ccgmpc.runtime._{name}",
            sources=[f"ccgmpc/runtime/{name}.c"],
            depends=["ccgmpc/runtime/ccg_common.h"],
            define_macros=[("CCG_PYTHON_MODULE", "1")],
            optional=True,
        )
        for name in ("polish", "ipm")
    ]
)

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
            "ccgmpc.runtime._polish",
            sources=["ccgmpc/runtime/polish.c"],
            depends=["ccgmpc/runtime/ccg_hot.h"],
            define_macros=[("CCG_PYTHON_MODULE", "1")],
            optional=True,
        ),
        Extension(
            "ccgmpc.runtime._ipm",
            sources=["ccgmpc/runtime/ipm.c"],
            depends=["ccgmpc/runtime/ccg_hot.h"],
            define_macros=[("CCG_PYTHON_MODULE", "1")],
            optional=True,
        ),
    ]
)

"""The compiled part of ccgmpc: the active-set polish, built when a C compiler is present.

Everything else is configured in pyproject.toml.  The extension is optional: without a
compiler the install succeeds and ``ccgmpc.runtime.polish`` uses its numpy engine.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "ccgmpc.runtime._polish",
            sources=["ccgmpc/runtime/polish.c"],
            define_macros=[("CCG_PYTHON_MODULE", "1")],
            optional=True,
        )
    ]
)

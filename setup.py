"""The compiled parts of ccgmpc, built when a C compiler is present: the active-set polish
and the dense interior-point solver.

Everything else is configured in pyproject.toml.  Both extensions are optional: without a
working C99 compiler the install succeeds and prints one line saying so; then
``ccgmpc.runtime.polish`` uses its numpy engine and the controller solves with Clarabel
(``ccgmpc info`` and ``Controller.backend_note`` name the backend that runs).
"""

import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

PORTABLE = "the portable backend (Clarabel + numpy polish) is used"


class OptionalBuildExt(build_ext):
    """build_ext that reports failed compilations in one line and carries on."""

    def run(self) -> None:
        self._failed: dict[str, str] = {}
        try:
            super().run()
        except Exception as err:
            self._failed.setdefault("ccgmpc.runtime", _line(err))
        if self._failed:
            names = ", ".join(self._failed)
            why = next(iter(self._failed.values()))
            print(f"ccgmpc: {names} not built ({why}); {PORTABLE}", file=sys.stderr)

    def build_extension(self, ext: Extension) -> None:
        try:
            super().build_extension(ext)
        except Exception as err:
            self._failed[ext.name] = _line(err)

    def copy_extensions_to_source(self) -> None:
        built = [ext for ext in self.extensions if ext.name not in self._failed]
        self.extensions, every = built, self.extensions
        try:
            super().copy_extensions_to_source()
        finally:
            self.extensions = every


def _line(err: Exception) -> str:
    return " ".join(str(err).split())[:120] or type(err).__name__


setup(
    cmdclass={"build_ext": OptionalBuildExt},
    ext_modules=[
        Extension(
            f"ccgmpc.runtime._{name}",
            sources=[f"ccgmpc/runtime/{name}.c"],
            depends=["ccgmpc/runtime/ccg_common.h"],
            define_macros=[("CCG_PYTHON_MODULE", "1")],
        )
        for name in ("polish", "ipm")
    ],
)

"""Exports of a build for other runtimes: the whole tick as a C99 library (:mod:`.c_library`)."""

from ccgmpc.export.c_library import ExportReport, export_c

__all__ = ["ExportReport", "export_c"]

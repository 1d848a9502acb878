"""Hydra callbacks: at the end of a sweep, merge its rows and write the report."""
from __future__ import annotations

import logging

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

log = logging.getLogger("skelbench")


class Report(Callback):
    """``on_multirun_end``: :func:`skelbench.report.build_report` over ``results_dir``."""

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        from .report import build_report

        if config.get("task", "deform") != "deform":
            return
        rep = config.get("report") or {}
        try:
            path = build_report(config.results_dir, rep.get("out_dir") or f"{config.results_dir}/report",
                                paper=rep.get("paper"))
        except Exception as e:  # noqa: BLE001 - a report failure must not hide the finished rows
            log.error("the report could not be built (%s: %s); the rows are in %s", type(e).__name__, e, config.results_dir)
            return
        print(f"report: {path}")

"""Run results: the files on disk with their provenance (:mod:`.io`) and what is read off them,
learning curves and window means with 95 % confidence intervals (:mod:`.summary`)."""

from dcob_jax.results.io import RunResult, environment_info, load_result, save_result
from dcob_jax.results.summary import (
    Curve, Summary, default_windows, format_summary, learning_curves, summarise, t975)

__all__ = ["Curve", "RunResult", "Summary", "default_windows", "environment_info", "format_summary",
           "learning_curves",
           "load_result", "save_result", "summarise", "t975"]

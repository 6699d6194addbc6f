"""Gradient-based (and baseline gradient-free) tuning of the TDC gains through the rollout.

from tuning import config, run
cfg = config.build(preset="quick")
summary = run.tune(cfg, "runs/tune-quick")
"""

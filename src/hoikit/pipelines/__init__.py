"""Pipelines: one subpackage per seed method, each exposing make_pipeline(cfg) and PRESETS."""

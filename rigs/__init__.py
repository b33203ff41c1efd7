"""Rig definitions and analytic IK (numpy and scipy only; never imports torch)."""

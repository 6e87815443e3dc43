"""Warp raytracer (work in progress)."""

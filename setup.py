"""The ``rastray`` namespace: the four top-level folders install as ``rastray.<folder>``.

Metadata lives in pyproject.toml; this file only maps folders to package names, so a new
subpackage (a renderer under impls/, say) is picked up without editing a list.
"""
from setuptools import find_packages, setup

FOLDERS = ("scenes", "impls", "harness", "reports")

packages, package_dir = [], {}
for folder in FOLDERS:
    packages.append(f"rastray.{folder}")
    packages += [f"rastray.{folder}.{p}" for p in find_packages(folder)]
    package_dir[f"rastray.{folder}"] = folder

setup(packages=packages, package_dir=package_dir)

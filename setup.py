"""Packaging: the source folders, mapped into the one installed namespace ``coordfit``.

The project keeps ``engine/`` and ``excel_addin/`` as top-level folders; installed, they
are ``coordfit.engine`` and ``coordfit.excel_addin``, so coordfit adds a single import
name to site-packages. Every sub-package under a folder is found automatically; the rest
of the metadata is in pyproject.toml.
"""
from setuptools import find_packages, setup

# installed package -> the folder it is built from
FOLDERS = {
    "coordfit": "coordfit",
    "coordfit.engine": "engine",
    "coordfit.excel_addin": "excel_addin",
    "coordfit.examples": "examples",
}


def namespaced_packages():
    """Each folder's package and every package found under it, with its installed name."""
    for name, folder in FOLDERS.items():
        yield name
        yield from (f"{name}.{sub}" for sub in find_packages(folder))


setup(packages=sorted(namespaced_packages()), package_dir=FOLDERS)

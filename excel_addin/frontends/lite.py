"""The files to paste into xlwings Lite, generated from the package so they never drift.

coordfit is not on a package index, so ``requirements.txt`` names the wheel the
user builds (``pip wheel . --no-deps -w dist``) and puts where the workbook can
fetch it: a URL (xlwings Lite installs wheels from URLs with micropip).

Examples
--------
>>> files = lite_files("https://example.org/coordfit-0.1.0-py3-none-any.whl")
>>> sorted(files)
['main.py', 'requirements.txt']
>>> "from coordfit.excel_addin.frontends.udfs import" in files["main.py"]
True
>>> files["requirements.txt"]
'https://example.org/coordfit-0.1.0-py3-none-any.whl\\n'
"""
from __future__ import annotations

import re
from urllib.parse import unquote, urlsplit

from ... import __version__
from ...engine.errors import InputError

NO_WHEEL = ("coordfit is not on a package index, so xlwings Lite cannot install it by name: "
            "build the wheel (pip wheel . --no-deps -w dist), put it where the workbook can "
            "fetch it (a web server, a GitHub release), and give its URL with --wheel URL")


# a wheel's file name: distribution-version(-build)?-python-abi-platform.whl (PEP 427)
WHEEL_NAME = re.compile(r"(?P<name>[^-]+)-(?P<version>[^-]+)(-\d[^-]*)?-(?P<python>[^-]+)-"
                        r"(?P<abi>[^-]+)-(?P<platform>[^-]+)\.whl")


def checked_wheel(wheel: str | None) -> str:
    """``wheel`` when it is the URL of this version's coordfit wheel, as xlwings Lite can
    install it (a pure-Python wheel fetched over http or https).

    Examples
    --------
    >>> import coordfit
    >>> url = f"https://example.org/dist/coordfit-{coordfit.__version__}-py3-none-any.whl"
    >>> checked_wheel(url) == url
    True
    >>> checked_wheel("https://example.org/numpy-2.0.0-py3-none-any.whl")
    Traceback (most recent call last):
    ...
    coordfit.engine.errors.InputError: 'https://example.org/numpy-2.0.0-py3-none-any.whl' is ...

    Raises
    ------
    InputError
        No wheel; not a URL (xlwings Lite fetches wheels over the web, not from this
        computer's files); not a ``.whl`` file; another package's wheel; another
        version's; or one built for a platform (Lite runs pure-Python wheels only).
    """
    if not wheel or not str(wheel).strip():
        raise InputError(NO_WHEEL)
    wheel = str(wheel).strip()
    url = urlsplit(wheel)
    filename = unquote(url.path.rsplit("/", 1)[-1])
    if not filename.endswith(".whl") or any(c.isspace() for c in wheel):
        raise InputError(f"{wheel!r} is not a wheel: give the URL of a coordfit-*.whl file")
    if url.scheme not in ("http", "https") or not url.netloc:
        raise InputError(f"{wheel!r} is not a URL: xlwings Lite installs wheels from the web "
                         "(micropip), not from this computer's files; put the wheel on a web "
                         "server or a GitHub release and give its https:// URL")
    parts = WHEEL_NAME.fullmatch(filename)
    want = f"coordfit-{__version__}-py3-none-any.whl"
    if parts is None:
        raise InputError(f"{filename!r} is not a wheel's file name (name-version-python-abi-"
                         f"platform.whl): give the URL of {want}")
    if parts["name"].lower().replace("_", "-") != "coordfit":
        raise InputError(f"{wheel!r} is the wheel of {parts['name']!r}, not of coordfit: give "
                         f"the URL of {want} (pip wheel . --no-deps -w dist)")
    if parts["version"] != __version__:
        raise InputError(f"{filename!r} is coordfit {parts['version']}, but this is coordfit "
                         f"{__version__}, whose functions main.py imports: give the URL "
                         f"of {want}")
    if parts["platform"] != "any" or parts["abi"] != "none":
        raise InputError(f"{filename!r} is built for {parts['abi']}-{parts['platform']}: "
                         f"xlwings Lite runs pure-Python wheels only; give the URL of {want}")
    return wheel


def lite_files(wheel: str | None) -> dict[str, str]:
    """``main.py`` and ``requirements.txt`` for an xlwings Lite workbook, installing
    coordfit from ``wheel`` (the URL of this version's built wheel).

    Raises
    ------
    InputError
        No wheel, or not this version's coordfit wheel (see :func:`checked_wheel`).
    """
    from . import live, udfs

    wheel = checked_wheel(wheel)
    funcs = [n for n in vars(udfs) if n.startswith("cf_")]
    scripts = [n for n in ("coordfit_run",) if hasattr(live, n)]
    main = (
        f"# coordfit {__version__} for xlwings Lite, written by 'coordfit lite'.\n"
        "# Regenerate it rather than editing it, so it matches the installed package.\n"
        f"from coordfit.excel_addin.frontends.udfs import {', '.join(sorted(funcs))}"
        "  # noqa: F401\n"
        f"from coordfit.excel_addin.frontends.live import {', '.join(scripts)}  # noqa: F401\n")
    return {"main.py": main, "requirements.txt": wheel + "\n"}

"""Packaging hygiene: the version in one place (package.xml), one console script per tool."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest

import crane_ros

ROOT = Path(__file__).resolve().parent.parent


def package_xml_version() -> str:
    version = ET.parse(ROOT / 'package.xml').getroot().findtext('version')
    assert version, 'package.xml has no <version>'
    return version.strip()


def test_version_comes_from_package_xml():
    assert crane_ros.__version__ == package_xml_version()
    assert importlib.metadata.version('crane_ros') == package_xml_version()


@pytest.mark.parametrize('path', ['setup.py', 'crane_ros/__init__.py'])
def test_no_second_version_literal(path):
    text = (ROOT / path).read_text()
    assert not re.search(r"""(\bversion\s*=|__version__\s*=)\s*['"]\d""", text), path


def test_version_fallback_without_metadata(monkeypatch):
    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(crane_ros, 'version', missing)
    source_xml = Path(crane_ros.__file__).resolve().parent.parent / 'package.xml'
    expected = package_xml_version() if source_xml.is_file() else '0+unknown'
    assert crane_ros._version() == expected


def test_one_console_script_per_tool():
    eps = [ep for ep in importlib.metadata.distribution('crane_ros').entry_points
           if ep.group == 'console_scripts']
    targets = [ep.value for ep in eps]
    assert len(targets) == len(set(targets)), sorted(targets)
    names = {ep.name for ep in eps}
    assert 'crane-sil' in names and 'crane_sil' not in names

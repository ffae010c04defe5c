"""The license: one LICENSE file, and every place that names a license agrees with it.

The package carries no per-file copyright headers, so it does not declare
``ament_copyright`` (whose test would require them); LICENSE at the top holds the terms.
"""

import pathlib
import xml.etree.ElementTree as ET

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_license_file_is_the_apache_2_text():
    text = (ROOT / 'LICENSE').read_text()
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text
    assert 'TERMS AND CONDITIONS FOR USE, REPRODUCTION, AND DISTRIBUTION' in text
    assert 'END OF TERMS AND CONDITIONS' in text


def test_package_xml_and_setup_py_declare_the_same_license():
    package = ET.parse(ROOT / 'package.xml').getroot()
    assert [e.text for e in package.findall('license')] == ['Apache-2.0']
    assert "license='Apache-2.0'" in (ROOT / 'setup.py').read_text()


def test_no_linter_is_declared_that_the_tests_do_not_run():
    # ament_flake8 and ament_pep257 are run by test_flake8.py and test_pep257.py; a
    # declared ament_copyright would need a test of its own and headers in every file.
    package = ET.parse(ROOT / 'package.xml').getroot()
    linters = {e.text for e in package.findall('test_depend') if e.text.startswith('ament_')}
    tests = {p.stem.replace('test_', 'ament_') for p in (ROOT / 'test').glob('test_*.py')}
    assert linters <= tests, linters - tests

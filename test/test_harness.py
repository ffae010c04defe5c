"""The test harness itself: derandomized Hypothesis draws depend on the test alone."""

import importlib.util
import sys

import conftest
from hypothesis import given, Phase, settings as hsettings, strategies as st
import pytest

_DRAWN = []


@hsettings(derandomize=True, max_examples=300, phases=[Phase.generate], deadline=None)
@given(st.floats(0.0, 1.0), st.integers(0, 10 ** 6), st.text(max_size=8))
def _record_draws(x, k, s):
    _DRAWN.append((x, k, s))


def _draws():
    _DRAWN.clear()
    _record_draws()
    return list(_DRAWN)


def _import_module_of_constants(path):
    """Import a fresh local module full of floats, integers and strings Hypothesis could use."""
    lines = [f'FLOATS = {[round(0.0123457 * i, 7) for i in range(1, 80)]!r}',
             f'INTEGERS = {[7919 * i for i in range(1, 80)]!r}',
             f'STRINGS = {["probe%02d" % i for i in range(40)]!r}']
    path.write_text('\n'.join(lines) + '\n')
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(conftest.HYPOTHESIS_PROFILE != 'ci',
                    reason="the explore profile keeps Hypothesis's own local constants")
def test_derandomized_draws_do_not_depend_on_the_imported_modules(tmp_path):
    before = _draws()
    assert len(before) >= 100
    module = _import_module_of_constants(tmp_path / 'cp_ptp_constants_probe.py')
    try:
        after = _draws()
    finally:
        sys.modules.pop(module.__name__, None)
    assert after == before
    constants = set(module.FLOATS) | set(module.INTEGERS) | set(module.STRINGS)
    assert not any(v in constants for draw in after for v in draw)
    # The same again: reproducible, not only unchanged once.
    assert _draws() == before


def test_fix_local_constants_reports_a_hypothesis_without_the_hook(monkeypatch):
    from hypothesis.internal.conjecture import providers
    monkeypatch.delattr(providers, '_get_local_constants')
    with pytest.raises(RuntimeError, match='_get_local_constants.*fix_local_constants'):
        conftest.fix_local_constants()

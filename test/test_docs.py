"""The documentation: links resolve, no page is orphaned, cited tests exist, sizes hold."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOC = ROOT / 'doc'
#: Pages other branches add; linked from the README before they arrive.
PAGES_ADDED_ELSEWHERE = {'blending.md', 'speed_override.md', 'jerk_profile.md',
                         'collisions.md', 'client.md'}
#: Pages every reader must find (the README's reference).
REQUIRED_PAGES = {'ros_interface.md', 'parameters.md', 'python_api.md', 'guarantees.md',
                  'benchmarks.md', 'design.md', 'errata.md'}

_LINK = re.compile(r'(?<!\\)\[[^\]]*\]\(([^)\s]+)\)')
_FENCE = re.compile(r'^(```|~~~).*?^\1', re.S | re.M)


def _pages():
    return [ROOT / 'README.md'] + sorted(DOC.glob('*.md'))


def _links(path):
    """Relative link targets of a Markdown page (code blocks skipped)."""
    text = _FENCE.sub('', path.read_text())
    return [t for t in _LINK.findall(text)
            if not re.match(r'[a-z]+:', t) and not t.startswith('#')] + [
        t for t in _LINK.findall(text) if t.startswith('#')]


def _anchors(path):
    """GitHub-style anchors of a Markdown page's headings."""
    text = _FENCE.sub('', path.read_text())
    out = set()
    for title in re.findall(r'^#+\s+(.*)$', text, re.M):
        slug = re.sub(r'[^\w\- ]', '', title.strip().lower()).replace(' ', '-')
        out.add(slug)
    return out


def test_anchor_rule_matches_github():
    # The slug rule the link check relies on: lower case, punctuation dropped, spaces to
    # dashes (backticks and slashes vanish).
    page = DOC / 'benchmarks.md'
    assert 'setpoint-stream-benchstreampy' in _anchors(page)
    assert 'the-executors-time-warp' in _anchors(DOC / 'design.md')


@pytest.mark.parametrize('page', _pages(), ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    broken = []
    for target in _links(page):
        path, _, anchor = target.partition('#')
        resolved = page if not path else (page.parent / path).resolve()
        if resolved.name in PAGES_ADDED_ELSEWHERE and not resolved.exists():
            continue
        if not resolved.exists():
            broken.append(f'{target}: no such file')
        elif anchor and resolved.suffix == '.md' and anchor not in _anchors(resolved):
            broken.append(f'{target}: no heading with anchor #{anchor}')
    assert not broken, f'{page.name}: ' + '; '.join(broken)


def test_no_doc_page_is_orphaned():
    # Every doc/*.md is reachable from the README through links of linked pages.
    reached, todo = set(), [ROOT / 'README.md']
    while todo:
        page = todo.pop()
        for target in _links(page):
            path = target.partition('#')[0]
            if not path:
                continue
            resolved = (page.parent / path).resolve()
            if resolved.suffix == '.md' and resolved.exists() and resolved not in reached:
                reached.add(resolved)
                todo.append(resolved)
    orphans = [p.name for p in DOC.glob('*.md') if p.resolve() not in reached]
    assert not orphans, f'not linked from the README or a linked page: {orphans}'
    assert REQUIRED_PAGES <= {p.name for p in reached}


def test_readme_is_a_landing_page():
    text = (ROOT / 'README.md').read_text()
    assert len(text.splitlines()) <= 200
    for name in PAGES_ADDED_ELSEWHERE | REQUIRED_PAGES:
        assert f'(doc/{name})' in text, name
    assert 'make test' in text and 'make demo' in text
    assert len(re.findall(r'!\[[^\]]+\]\(doc/[\w.]+\.png\)', text)) == 2


def test_errata_page_keeps_a_place_for_the_short_ramps_section():
    text = (DOC / 'errata.md').read_text()
    assert 'Short ramps in stretched profiles' in text


@pytest.mark.parametrize('page', _pages(), ids=lambda p: p.name)
def test_cited_tests_exist(page):
    # A page that names `test_x.py::test_y` names a test that is there (renamed tests
    # would otherwise leave the docs pointing at nothing).
    text = page.read_text()
    missing, cited, module = [], 0, None
    # `::test_y` alone belongs to the test file named last before it.
    for match in re.finditer(r'(test_\w+\.py)|::(test_\w+)', text):
        if match.group(1):
            module = match.group(1)
            continue
        cited += 1
        source = ROOT / 'test' / module
        if not source.exists() or not re.search(
                rf'^def {match.group(2)}\b', source.read_text(), re.M):
            missing.append(f'{module}::{match.group(2)}')
    assert not missing, missing
    if page.name == 'errata.md':
        assert cited >= 15   # every departure names the tests that pin it


def test_repository_cites_only_what_ships():
    # Code, tests, benchmarks and docs explain in their own words; no pointers to
    # documents or trackers outside the repository.
    pattern = re.compile(r'(issue|Issue) [0-9]+|DESIGN\.md|ERRATA|errata [0-9]'
                         r'|lecture_continuous_path_control')
    found = []
    for path in [*ROOT.glob('cp_ptp_planner/**/*.py'), *ROOT.glob('test/*.py'),
                 *ROOT.glob('bench/*.py'), *ROOT.glob('examples/*.py'), *_pages()]:
        if path.name == 'test_docs.py':
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if pattern.search(line):
                found.append(f'{path.relative_to(ROOT)}:{i}: {line.strip()}')
    assert not found, '\n'.join(found)

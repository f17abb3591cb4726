"""The README stays a small front door and the docs stay linked: README.md at most 6 KB, every
relative link of README.md, CONTRIBUTING.md and docs/*.md resolving to a file, every ``make``
target the README names existing, every result JSON the docs cite present, no issue numbers."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / 'README.md'
PAGES = [README, ROOT / 'CONTRIBUTING.md', *sorted((ROOT / 'docs').glob('*.md'))]
README_MAX_BYTES = 6 * 1024

#: pages linked from README and docs/index.md that are written alongside; a page here may be
#: missing. Remove each entry once its page is in the tree.
LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)(?:\s+"[^"]*")?\)')
ISSUE = re.compile(r'\bissues? ?#?\d+|(?<![\w/])#\d+\b', re.IGNORECASE)


def _links(page: Path) -> list[str]:
    text = re.sub(r'```.*?```', '', page.read_text(encoding='utf-8'), flags=re.DOTALL)
    return [m.group(1) for m in LINK.finditer(text)]


def _relative(target: str) -> bool:
    return not re.match(r'^[a-z][a-z0-9+.-]*:', target) and not target.startswith('#')


def test_readme_is_at_most_6_kb():
    size = len(README.read_bytes())
    assert size <= README_MAX_BYTES, f'README.md is {size} bytes; move reference material into docs/'


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    missing = []
    for target in _links(page):
        if not _relative(target):
            continue
        path = (page.parent / target.split('#', 1)[0]).resolve()
        if not path.exists():
            missing.append(target)
    assert not missing, f'{page.relative_to(ROOT)} links to files that do not exist: {missing}'


def test_the_readme_links_to_the_docs_index():
    assert 'docs/index.md' in _links(README)


def test_every_make_target_the_readme_names_exists():
    targets = set(re.findall(r'^([A-Za-z][\w-]*):', (ROOT / 'Makefile').read_text(), flags=re.MULTILINE))
    # as a command: in backticks or at the start of a line of a code block
    named = set(re.findall(r'(?:`|^)make ([a-z][\w-]*)', README.read_text(encoding='utf-8'), flags=re.MULTILINE))
    assert named, 'the README names no make target'
    assert named <= targets, f'README names make targets the Makefile lacks: {sorted(named - targets)}'


@pytest.mark.parametrize('page', [ROOT / 'docs' / 'results.md', ROOT / 'docs' / 'benchmarks.md', README],
                         ids=lambda p: p.name)
def test_every_cited_result_json_exists(page):
    results = ROOT / 'bench' / 'results'
    cited = set(re.findall(r'`(?:bench/results/)?((?:experiments/)?[\w.-]+\.json)`', page.read_text(encoding='utf-8')))
    cited.discard('summary.json')
    assert all((results / c).is_file() for c in cited), \
        f'{page.name} cites results that bench/results lacks: {sorted(c for c in cited if not (results / c).is_file())}'


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_issue_numbers(page):
    # upstream bug references (ros2/rclpy#1452) name why a workaround exists; the project's own
    # issue numbers say nothing to a reader of the tree
    text = re.sub(r'[\w-]+/[\w-]+#\d+', '', page.read_text(encoding='utf-8'))
    assert not ISSUE.findall(text), f'{page.relative_to(ROOT)}: {ISSUE.findall(text)}'

"""The repository keeps the product apart from the lab notebook.

- every file in results/ is cited by its path from README.md or doc/*.md, where the command
  that regenerates it is named (an uncited output is a note nobody reads);
- no tracked Python file edits sys.path: benchmarks and studies run as `python -m
  benchmarks.NAME` / `python -m studies.NAME.SCRIPT` from the repository root;
- no tracked file is named after a round of work (session3.txt, round2.md): a name says what
  the file shows.
"""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PATH_EDIT = 'sys.path' + '.insert'          # spelt apart so that this file does not match
ROUND_NAME = re.compile(r'(session|round)[_-]?\d', re.IGNORECASE)


def _tracked() -> list[str]:
    if shutil.which('git') is None or not (REPO / '.git').exists():
        pytest.skip('not a git checkout')
    out = subprocess.run(['git', 'ls-files'], cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip('git ls-files failed: ' + out.stderr.strip())
    return [line for line in out.stdout.splitlines() if (REPO / line).is_file()]


def _docs_text() -> str:
    files = [REPO / 'README.md', *sorted((REPO / 'doc').glob('*.md'))]
    return '\n'.join(f.read_text() for f in files if f.is_file())


def test_every_results_file_is_cited_from_the_readme_or_doc():
    text = _docs_text()
    results = sorted(p for p in (REPO / 'results').rglob('*') if p.is_file())
    assert results, 'results/ is empty'
    uncited = [p.relative_to(REPO).as_posix() for p in results
               if p.relative_to(REPO).as_posix() not in text]
    assert not uncited, f'results files cited nowhere in README.md or doc/: {uncited}'


def test_no_tracked_python_file_edits_sys_path():
    offenders = [f for f in _tracked() if f.endswith('.py')
                 and PATH_EDIT in (REPO / f).read_text(errors='replace')]
    assert not offenders, f'{PATH_EDIT} in: {offenders} (run them with python -m instead)'


def test_no_tracked_file_is_named_after_a_round_of_work():
    offenders = [f for f in _tracked() if ROUND_NAME.search(Path(f).name)]
    assert not offenders, f'files named after a round of work: {offenders}'

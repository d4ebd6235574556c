"""The tutorials' python blocks run as written (they are sized to be fast)."""

import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAGES = ["tutorials/airl_in_torchrl.md"]


@pytest.mark.parametrize("page", PAGES)
def test_page_runs(page, capsys):
    text = (DOCS / page).read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, f"no python blocks in {page}"
    namespace: dict = {}
    exec(compile("\n".join(blocks), str(DOCS / page), "exec"), namespace)

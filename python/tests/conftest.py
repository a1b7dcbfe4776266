from pathlib import Path

import pytest

PATTERNS = Path(__file__).resolve().parent.parent / "patterns"


@pytest.fixture
def patterns_dir() -> Path:
    return PATTERNS

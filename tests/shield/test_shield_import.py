"""tests/shield/ is a test folder, never the `shield` package (pytest runs with --import-mode=importlib)."""

from pathlib import Path

import shield


def test_shield_is_the_package_not_the_test_folder():
    assert shield.__file__ is not None, "a namespace package: tests/shield/ shadows the shield package"
    where = Path(shield.__file__).resolve()
    assert where.name == "__init__.py" and "tests" not in where.parts
    assert hasattr(shield, "Shield") and hasattr(shield, "plan_with_rules")

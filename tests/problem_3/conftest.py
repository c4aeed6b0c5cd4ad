"""Fixtures shared by Problem 3's tests."""
import pytest

from kit import load


@pytest.fixture(scope="module")
def a2c():
    """The kit's A2C.py (the submission's, under --kit-root)."""
    return load(3, "A2C")


@pytest.fixture(scope="module")
def tf():
    import tensorflow
    return tensorflow

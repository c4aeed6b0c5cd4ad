"""Fixtures shared by Problem 3's tests."""
import pytest

from kit import load


@pytest.fixture(scope="module")
def a2c():
    """The kit's Problem_3/A2C.py."""
    return load(3, "A2C")


@pytest.fixture(scope="module")
def tf():
    import tensorflow
    return tensorflow

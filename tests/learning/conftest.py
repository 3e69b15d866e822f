"""The ``slow`` marker, registered here too so these tests collect on a checkout whose pytest
configuration does not list it yet (registering a marker twice is harmless)."""


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: end-to-end tests over ~10 s, run after the fast suite")

"""Shared test fixtures: every DEM test that takes ``device`` runs on each device
present ("cpu" always, "cuda:N" where there is a GPU)."""


def _devices():
    import warp as wp

    wp.config.quiet = True
    wp.init()
    return ["cpu"] + [d.alias for d in wp.get_cuda_devices()]


def pytest_generate_tests(metafunc):
    if "device" in metafunc.fixturenames:
        metafunc.parametrize("device", _devices())

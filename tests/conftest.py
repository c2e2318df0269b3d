import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def pytest_configure(config):
    """A test key for the authenticated frames (docs/frames.md, Authentication),
    generated once in the system's temporary directory (shared by xdist workers),
    never in the repository; every build and transport of the tests uses it."""
    import os
    import tempfile

    from sim_harness.verify.transports.auth import KEY_ENV, new_key_file
    d = Path(tempfile.gettempdir()) / f"tvcfdi-test-key-{os.getuid()}"
    d.mkdir(mode=0o700, exist_ok=True)
    key = d / "test.key"
    try:
        new_key_file(key)
    except FileExistsError:
        pass
    os.environ[KEY_ENV] = str(key)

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
    st = d.stat()
    if st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise RuntimeError(f"{d}: the test key directory is not private to you "
                           f"(uid {st.st_uid}, mode {st.st_mode & 0o777:o}); remove it")
    key = d / "test.key"
    try:
        new_key_file(key)
    except FileExistsError:
        pass
    os.environ[KEY_ENV] = str(key)

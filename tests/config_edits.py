"""Configuration-text edits and the bad-configuration check shared by the tests."""
import re

import pytest

from codegen.config import ConfigError, load_config
from tvcfdi.fly_safe_firmware import main as generate_firmware


def with_residual_option(text, residual, key, value):
    """The configuration text with ``key = value`` (None: no such line) in ``[fdi.residuals.<residual>]``."""
    head = re.search(rf"^\[fdi\.residuals\.{residual}\]\n", text, re.M)
    end = head.end() + re.search(r"^\[|\Z", text[head.end():], re.M).start()
    body = re.sub(rf"^{key}\s*=.*\n", "", text[head.end():end], flags=re.M)
    return text[:head.end()] + body + (f"{key} = {value}\n" if value else "") + text[end:]


def assert_config_refused(tmp_path, capsys, text, words):
    """``text`` raises a ConfigError naming every one of ``words``, and
    generate-firmware exits 2 on it, without a traceback or any output."""
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert all(w in str(err.value) for w in words), str(err.value)
    out = tmp_path / "out"
    assert generate_firmware(["--config", str(bad), "--out", str(out)]) == 2
    assert "Traceback" not in capsys.readouterr().err and not out.exists()

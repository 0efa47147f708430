"""A config refused in one line that names the field (issue 11's rule), for the option tests."""

from ctsac_jax import config as C


def assert_refused(overrides, field: str, msg: str, base: str = "smoke"):
    try:
        C.validate(C.apply_overrides(C.load(base), overrides))
    except C.ConfigError as e:
        assert field in str(e) and msg in str(e), e
        assert "\n" not in str(e).strip(), e
    else:
        raise AssertionError(f"{overrides} accepted")

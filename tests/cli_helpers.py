"""Helpers of the tests of the command line's one-line errors."""


def run(capsys, *args):
    """``trajdb ARGS`` in this process (the entry point of ``python -m trajdb.cli``): (exit code, stderr)."""
    from trajdb.cli import main

    capsys.readouterr()
    rc = main(list(args))
    return rc, capsys.readouterr().err


def one_line_error(result, *fragments):
    """``result`` of :func:`run` is exit 2 with one line ``trajdb: error: ...`` holding every fragment."""
    rc, err = result
    assert rc == 2, err[-2000:]
    assert err.count("\n") == 1 and err.startswith("trajdb: error: "), err[-2000:]
    assert "Traceback" not in err
    for f in fragments:
        assert f in err, (f, err)

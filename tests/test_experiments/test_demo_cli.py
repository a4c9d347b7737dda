"""The demo's command line: bad input is refused before any work, nothing is overwritten."""

from experiments import dcs_demo


def test_bad_value_exits_nonzero_with_message(tmp_path, capsys):
    out = tmp_path / "r"
    assert dcs_demo.main(["--out", str(out), "--n-max", "1"]) == 2
    err = capsys.readouterr().err
    assert "--n-max = 1 is out of range" in err and "Traceback" not in err
    assert not out.exists()


def test_existing_results_are_not_overwritten(tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "results.json").write_text("keep me")
    assert dcs_demo.main(["--out", str(out)]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert (out / "results.json").read_text() == "keep me"

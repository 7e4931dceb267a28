"""``rbcvision batch``: user mistakes exit 2 with one line, before any cluster starts."""


import pytest

from rbcvision.cli import main


@pytest.mark.parametrize("text, expected", [
    ("path,fps\nrec.tif,100\n", "lacks column(s) ['um_per_px']"),
    ("path,um_per_px,fps\nrec.tif,abc,100\n", "non-numeric value 'abc'"),
    ("path,um_per_px,fps\n", "has no recordings"),
    ("", "the manifest is empty"),
    ("path,um_per_px,fps\na/rec.tif,0.5,100\na/rec.avi,0.5,100\n", "listed twice"),
])
def test_bad_manifest_is_one_line_exit_2(tmp_path, capsys, monkeypatch, text, expected):
    import rbcvision.batch.runner as runner

    def no_cluster(*args, **kwargs):
        raise AssertionError("a cluster was started for a manifest that cannot run")

    monkeypatch.setattr(runner, "open_client", no_cluster)
    manifest = tmp_path / "manifest.csv"
    manifest.write_text(text)
    code = main(["batch", str(manifest), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("rbcvision batch: error: ")
    assert expected in err
    assert not (tmp_path / "out").exists()


def test_missing_manifest_config_or_bad_workers_exit_2(tmp_path, capsys):
    assert main(["batch", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "no such manifest" in capsys.readouterr().err
    manifest = tmp_path / "m.csv"
    manifest.write_text("path,um_per_px,fps\nrec.tif,0.5,100\n")
    assert main(["batch", str(manifest), "--out", str(tmp_path / "o"),
                 "--config", str(tmp_path / "none.toml")]) == 2
    assert "no such config file" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[clusters]\nlength_factr = 1.5\n")
    assert main(["batch", str(manifest), "--out", str(tmp_path / "o"),
                 "--config", str(bad)]) == 2
    assert "unknown key(s) ['length_factr']" in capsys.readouterr().err
    assert main(["batch", str(manifest), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert "--workers must be at least 1" in capsys.readouterr().err
    assert main(["batch", str(manifest), "--out", str(tmp_path / "o"), "--retries", "-1"]) == 2
    assert "retries" in capsys.readouterr().err


def test_batch_command_end_to_end(tmp_path, capsys):
    from test_batch_pipeline import write_clip

    data = tmp_path / "data"
    data.mkdir()
    write_clip(data / "good.tif", 30, seed=4)
    (data / "bad.tif").write_bytes(b"II*\0" + bytes(64))
    manifest = data / "manifest.csv"
    manifest.write_text("path,um_per_px,fps\ngood.tif,0.4,300\nbad.tif,0.4,300\n")
    out = tmp_path / "out"
    args = ["batch", str(manifest), "--out", str(out), "--scheduler", "sync", "-q",
            "--format", "csv"]
    assert main(args) == 1  # a recording failed: non-zero, the rest is done
    captured = capsys.readouterr()
    assert captured.out.startswith("2 recordings: 1 done, 0 already done, 1 failed;")
    assert "1 recording(s) failed, reasons in" in captured.err
    assert (out / "good" / "cells.csv").is_file() and (out / "good" / "summary.json").is_file()
    failures = (out / "failures.csv").read_text().splitlines()
    assert failures[0] == "key,path,reason,attempts" and failures[1].startswith("bad,")
    assert main(args) == 1
    assert capsys.readouterr().out.startswith("2 recordings: 0 done, 1 already done, 1 failed")

"""Experiment configs from TOML: a bad file is rejected before any work, naming the file, the key
and the allowed values; flags override the file; a saved config reads back to the same run."""

import pytest

from waveman.cli import main
from waveman.configio import ConfigError, write_toml
from waveman.evaluate.config import CrossDistanceConfig, CrossPositionConfig, load, save


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, words", [
    ('data = "d"\nout = "o"\nrecipee = "cotrain"\n', ["run.toml", "recipee", "allowed:", "recipe"]),
    ('data = "d"\nout = "o"\nseeds = "three"\n', ["run.toml", "seeds", "expected an integer"]),
    ('data = "d"\nout = "o"\nseeds = 0\n', ["run.toml", "seeds", ">= 1"]),
    ('data = "d"\nout = "o"\nrecipe = "fancy"\n', ["run.toml", "recipe", "'plain', 'cotrain'"]),
    ('data = "d"\nout = "o"\nmethods = ["ours", "magic"]\n', ["run.toml", "magic", "alignment+enhancement"]),
    ('data = "d"\nout = \n', ["run.toml", "not valid TOML"]),
])
def test_a_bad_file_names_the_file_the_key_and_the_allowed_values(tmp_path, text, words):
    path = _write(tmp_path / "run.toml", text)
    with pytest.raises(ConfigError) as e:
        load(CrossDistanceConfig, path)
    for w in words:
        assert w in str(e.value)


def test_the_cli_rejects_a_bad_file_in_one_line_before_any_work(tmp_path, capsys):
    path = _write(tmp_path / "run.toml", f'data = "{tmp_path}"\nout = "{tmp_path / "o"}"\nsedes = 2\n')
    assert main(["evaluate", "cross-distance", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("waveman evaluate cross-distance: error:") and "sedes" in err[0]
    assert not (tmp_path / "o").exists()
    assert main(["evaluate", "cross-position", "--config", str(path)]) == 2  # the other protocol's keys differ
    assert "sedes" in capsys.readouterr().err


def test_a_required_field_missing_from_file_and_flags_is_named(tmp_path):
    with pytest.raises(ConfigError, match="data: required; give --data"):
        load(CrossDistanceConfig, None, out="o")


def test_flags_override_the_file_and_a_saved_config_reads_back(tmp_path):
    path = _write(tmp_path / "run.toml", 'data = "d"\nout = "o"\nrecipe = "cotrain"\nseeds = 3\n')
    cfg = load(CrossDistanceConfig, path, seeds=1, holdout_users=("806",))
    assert (cfg.recipe, cfg.seeds, cfg.holdout_users) == ("cotrain", 1, ("806",))
    save(cfg.resolved(), tmp_path / "again.toml")
    assert load(CrossDistanceConfig, tmp_path / "again.toml") == cfg.resolved()
    cp = CrossPositionConfig(data="d.h5", out="o", preset="quick", tables=("ablation",), figures=False)
    save(cp, tmp_path / "cp.toml")
    assert load(CrossPositionConfig, tmp_path / "cp.toml") == cp


def test_write_toml_round_trips_strings_numbers_booleans_and_lists(tmp_path):
    from waveman.configio import read_toml

    data = {"a": 'quote " and \\ slash', "b": 1, "c": 0.1, "d": True, "e": [1.2, 3.0], "f": ["x", "y"]}
    assert read_toml(write_toml(tmp_path / "x.toml", data)) == data
    with pytest.raises(ConfigError, match="g: cannot write"):
        write_toml(tmp_path / "y.toml", {"g": {"nested": 1}})

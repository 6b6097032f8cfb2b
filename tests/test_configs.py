"""The training configs that override a base (a ``config:`` key, then dotted keys) resolve to the
settings they stand for, through the same LightningCLI parser that ``hdrnet fit`` uses."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hdrnet.cli import main

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _resolved(name: str, capsys: pytest.CaptureFixture[str]) -> dict:
    """``hdrnet fit -c configs/<name> --print_config``, parsed."""
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "-c", str(CONFIGS / name), "--print_config"])
    assert exit_info.value.code in (0, None)
    return yaml.safe_load(capsys.readouterr().out)


@pytest.fixture(scope="module")
def base() -> dict:
    """train_2exp.yaml as written: the full base (plain YAML, no ``config:`` key)."""
    cfg = yaml.safe_load((CONFIGS / "train_2exp.yaml").read_text())
    assert "config" not in cfg
    return cfg


def test_train_3exp_is_the_base_with_three_exposures(base, capsys):
    three = _resolved("train_3exp.yaml", capsys)
    assert base["data"]["exposures"] == [-2.0, 1.0]
    assert three["data"]["exposures"] == [-2.0, 0.0, 2.0]
    assert three["trainer"]["logger"]["init_args"]["name"] == "train_3exp"
    assert three["trainer"]["callbacks"][0]["init_args"]["dirpath"] == "checkpoints/train_3exp"
    # what the override does not name is the base's
    for key in ("max_steps", "val_check_interval", "gradient_clip_val", "log_every_n_steps"):
        assert three["trainer"][key] == base["trainer"][key]
    for key, value in base["model"]["loss"]["init_args"].items():
        assert three["model"]["loss"]["init_args"][key] == pytest.approx(value)
    assert three["model"]["optimizer"]["init_args"]["lr"] == pytest.approx(
        base["model"]["optimizer"]["init_args"]["lr"])
    for key, value in base["data"].items():
        if key != "exposures":
            assert three["data"][key] == value, key


def test_finetune_2exp_is_the_base_with_its_overrides(base, capsys):
    fine = _resolved("finetune_2exp.yaml", capsys)
    assert fine["model"]["weights"] == "default"
    assert fine["model"]["net"]["init_args"]["unseen_fill"] is True
    assert fine["model"]["loss"]["init_args"]["hdr_linear"] == pytest.approx(1.0)
    assert fine["model"]["optimizer"]["init_args"]["lr"] == pytest.approx(2e-4)
    assert fine["model"]["scheduler"]["init_args"]["T_max"] == 1500
    assert fine["data"]["photo_probability"] == pytest.approx(0.6)
    assert fine["data"]["max_motion"] == pytest.approx(40.0)
    assert fine["data"]["crop_size"] == 160
    assert fine["trainer"]["callbacks"][0]["class_path"].endswith("AtomicModelCheckpoint")
    for key in ("ec_grad", "ec_motion", "et", "flow", "missing"):
        assert fine["model"]["loss"]["init_args"][key] == pytest.approx(
            base["model"]["loss"]["init_args"][key])
    assert fine["data"]["exposures"] == base["data"]["exposures"]


def test_heads_2exp_freezes_the_flow_cnn_of_the_shipped_model(base, capsys):
    heads = _resolved("heads_2exp.yaml", capsys)
    fine = yaml.safe_load((CONFIGS / "finetune_2exp.yaml").read_text())
    assert heads["model"]["frozen"] == ["flow_net"]
    assert heads["model"]["weights"] == "default"
    assert heads["data"]["seed"] == 4  # fresh windows, not the fine-tune's
    assert heads["trainer"]["callbacks"][0]["init_args"]["dirpath"] == "checkpoints/heads_2exp"
    assert heads["model"]["scheduler"]["init_args"]["T_max"] == heads["trainer"]["max_steps"]
    for key in ("crop_size", "photo_probability", "max_motion"):
        assert heads["data"][key] == fine[f"data.{key}"], key


def test_oracle_merge_2exp_trains_the_shipped_merge_on_true_exposures(capsys):
    oracle = _resolved("oracle_merge_2exp.yaml", capsys)
    fine = yaml.safe_load((CONFIGS / "finetune_2exp.yaml").read_text())
    assert oracle["model"]["oracle_merge"] is True
    assert oracle["model"]["weights"] == "default"
    assert oracle["data"]["seed"] == 5  # fresh windows
    assert oracle["trainer"]["callbacks"][0]["init_args"]["dirpath"] == \
        "checkpoints/oracle_merge_2exp"
    assert oracle["model"]["scheduler"]["init_args"]["T_max"] == oracle["trainer"]["max_steps"]
    for key in ("crop_size", "photo_probability", "max_motion"):
        assert oracle["data"][key] == fine[f"data.{key}"], key


def test_heads_2exp_mse_adds_the_squared_linear_term_to_heads_2exp(capsys):
    heads = _resolved("heads_2exp.yaml", capsys)
    mse = _resolved("heads_2exp_mse.yaml", capsys)
    loss, base_loss = mse["model"]["loss"]["init_args"], heads["model"]["loss"]["init_args"]
    assert loss["hdr_linear_mse"] == pytest.approx(20.0) and base_loss["hdr_linear_mse"] == 0.0
    assert loss["hdr_linear"] == base_loss["hdr_linear"]
    assert mse["model"]["frozen"] == ["flow_net"]
    assert mse["trainer"]["callbacks"][0]["init_args"]["dirpath"] == "checkpoints/heads_2exp_mse"
    assert mse["trainer"]["logger"]["init_args"]["name"] == "heads_2exp_mse"
    assert mse["data"] == heads["data"] and mse["trainer"]["max_steps"] == heads["trainer"]["max_steps"]


def test_finetune_3exp_overrides_steps_rate_and_weights(base, capsys):
    two = _resolved("finetune_2exp.yaml", capsys)
    fine = _resolved("finetune_3exp.yaml", capsys)
    assert fine["trainer"]["max_steps"] == 400
    assert fine["trainer"]["val_check_interval"] == 100
    assert fine["trainer"]["callbacks"][0]["init_args"]["every_n_train_steps"] == 50
    assert fine["trainer"]["callbacks"][0]["init_args"]["dirpath"] == "checkpoints/finetune_3exp"
    assert fine["model"]["optimizer"]["init_args"]["lr"] == pytest.approx(3e-4)
    assert fine["model"]["optimizer"]["init_args"]["weight_decay"] == pytest.approx(
        base["model"]["optimizer"]["init_args"]["weight_decay"])
    assert fine["model"]["scheduler"]["init_args"]["T_max"] == 400
    # the shipped 2-exposure model by name, not a repo-relative path; no 3-exposure weights
    assert fine["model"]["transfer_weights"] == "shipped:2"
    assert fine["model"]["weights"] is None
    assert fine["data"]["exposures"] == [-2.0, 0.0, 2.0]
    # the data and loss are the 2-exposure fine-tune's
    for key in ("crop_size", "photo_probability", "max_motion", "val_samples"):
        assert fine["data"][key] == two["data"][key], key
    assert fine["model"]["loss"] == two["model"]["loss"]
    assert fine["trainer"]["gradient_clip_val"] == base["trainer"]["gradient_clip_val"]


def test_shipped_weights_specs():
    from hdrnet.module import weights_source

    assert weights_source("default", 3) == (None, 3)
    assert weights_source("shipped:2", 3) == (None, 2)
    assert weights_source("runs/x.ckpt", 2) == ("runs/x.ckpt", 2)
    with pytest.raises(ValueError, match="shipped:2 and shipped:3"):
        weights_source("shipped:4", 2)


def test_the_flow_input_ablation_pair_differs_only_in_the_cnn_input(base, capsys):
    """ablation_matched_2exp / ablation_cnn_only_2exp: the same training (from scratch, the
    image-matching weightless parts off) except ``exposure_matched`` and the run's names."""
    matched = _resolved("ablation_matched_2exp.yaml", capsys)
    cnn_only = _resolved("ablation_cnn_only_2exp.yaml", capsys)
    nets = [cfg["model"]["net"]["init_args"] for cfg in (matched, cnn_only)]
    assert (nets[0]["exposure_matched"], nets[1]["exposure_matched"]) == (True, False)
    for net in nets:
        for part in ("coarse_hypothesis", "local_search", "global_motion", "unseen_fill"):
            assert net[part] is False, part
    assert matched["model"].get("weights") is None  # from scratch
    for cfg, name in ((matched, "ablation_matched_2exp"), (cnn_only, "ablation_cnn_only_2exp")):
        assert cfg["trainer"]["logger"]["init_args"]["name"] == name
        assert cfg["trainer"]["callbacks"][0]["init_args"]["dirpath"] == f"checkpoints/{name}"
        cfg["trainer"]["logger"]["init_args"]["name"] = "run"
        cfg["trainer"]["callbacks"][0]["init_args"]["dirpath"] = "run"
        cfg["model"]["net"]["init_args"]["exposure_matched"] = None
    assert matched == cnn_only
    assert matched["data"] == {**matched["data"], **{k: v for k, v in base["data"].items()
                                                      if k != "val_samples"}}


def test_heads_2exp_quiet_trains_the_heads_on_quieter_cameras_and_moving_object_pans(capsys):
    from hdrnet.data.datamodule import HDRVideoDataModule

    quiet = _resolved("heads_2exp_quiet.yaml", capsys)
    heads = _resolved("heads_2exp.yaml", capsys)
    assert quiet["model"]["frozen"] == ["flow_net"] and quiet["model"]["weights"] == "default"
    data = quiet["data"]
    assert data["noise_scale"] == [0.1, 1.0] and heads["data"]["noise_scale"] == 1.0
    assert data["pan_fraction"] == 0.5 and data["pan_object"] is True
    assert quiet["trainer"]["callbacks"][0]["init_args"]["dirpath"] == \
        "checkpoints/heads_2exp_quiet"
    assert quiet["model"]["scheduler"]["init_args"]["T_max"] == quiet["trainer"]["max_steps"]
    for key in ("crop_size", "photo_probability", "max_motion"):
        assert data[key] == heads["data"][key], key
    dm = HDRVideoDataModule(**{**data, "train_samples": 4, "num_workers": 0})
    assert dm.noise_scale == (0.1, 1.0)

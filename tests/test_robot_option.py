"""``--robot`` on the command lines (ROS-free): annvs-bench and annvs-dataset run another arm's
scenarios with the analytic laws, annvs-run gives the sim the arm and its scenario's start; the
ANN is refused in one line (exit 2) for an arm without its network (``ann.shipped_model``) or
with another chain's."""

from __future__ import annotations

import json

import numpy as np
import pytest

from annvs import cli
from annvs_controller.ann import INPUT_NAMES
from annvs_learning import dataset, evaluate
from annvs_scenarios.scenarios import FAMILIES, default_scenario, robot_named, sample_scenario


@pytest.mark.parametrize(("name", "ann"), [("ur5", True), ("xarm7", False)])
def test_the_bench_servos_another_arm_with_its_network_if_it_has_one(name, ann, tmp_path,
                                                                     capsys):
    """The UR5's shipped network (models/ur5) has its rows; an arm without one, none."""
    out = tmp_path / f"{name}.json"
    assert evaluate.main(["--robot", name, "--laws", "jacobian", "--starts", "3", "--families",
                          "nominal", "--workers", "1", "--no-progress", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert list(rows) == ["nominal | jacobian", *(["nominal | ann r0"] if ann else [])]
    assert all(r["success"] == 1.0 for r in rows.values())
    assert f"robot {name}," in capsys.readouterr().out


def test_the_dataset_labels_the_ur5s_episodes(tmp_path):
    out = tmp_path / "p.npz"
    assert dataset.main(["--robot", "ur5", "--episodes", "1", "--family", "nominal",
                         "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    p = dataset.load(out)
    assert p.meta["robot"] == "ur5" and p.Y.shape == (len(p.X), 6)
    start = sample_scenario(dataset.SEED_START, FAMILIES["nominal"].space, robot_named("ur5"))
    q = [p.X[0, INPUT_NAMES.index(f"q{i}")] for i in range(1, 7)]
    np.testing.assert_allclose(q, start.q0, atol=1e-9)  # the first pattern: the UR5's start


def test_annvs_run_gives_the_sim_the_arm_and_its_start(tmp_path):
    args = cli.parse_args(["--robot", "ur5", "--no-record", "--out", str(tmp_path)])
    scenario = default_scenario(robot_named("ur5"))
    sim = cli.node_params(args, scenario)["annvs-sim"]
    assert sim["robot"] == "ur5" and sim["initial_q"] == scenario.q0.tolist()


NO_NETWORK = "no network for robot xarm7: no "
PUMAS = "models/ann.safetensors is the network of puma560 (chain b103513065184389), this arm's is "


@pytest.mark.parametrize(("main", "argv", "option", "why"), [
    (evaluate.main, ["--robot", "xarm7", "--refine", "0"], "--model, --refine", NO_NETWORK),
    (evaluate.main, ["--robot", "panda", "--model", "models/ann.safetensors"],
     "--model, --refine", PUMAS),
    (dataset.main, ["--robot", "ur5", "--model", "models/ann.safetensors"], "--model", PUMAS),
    (cli.parse_args, ["--robot", "xarm7", "--law", "ann"], "--law ann", NO_NETWORK),
    (cli.parse_args, ["--robot", "xarm7", "--compare"], "--compare", NO_NETWORK),
], ids=["bench-refine", "bench-model", "dataset-model", "run-ann", "run-compare"])
def test_the_ann_is_refused_for_an_arm_without_its_network_in_one_line(main, argv, option, why,
                                                                        capsys):
    """No model shipped for the arm (``ann.shipped_model``), or a model of another chain."""
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    errors = [ln for ln in capsys.readouterr().err.splitlines() if "error:" in ln]
    assert len(errors) == 1 and f"error: {option}: {why}" in errors[0], errors


def test_the_dataset_lays_out_a_redundant_arms_patterns(tmp_path):
    """Eq. 15's inputs for the Panda's 7 joints: 3·16 + 2·7 = 62 (``ann.layout``), 7 outputs."""
    from annvs_controller.ann import layout

    out = tmp_path / "p.npz"
    assert dataset.main(["--robot", "panda", "--episodes", "1", "--family", "nominal",
                         "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    p = dataset.load(out)
    names = layout(7).names
    assert p.X.shape == (len(p.X), 62) and p.Y.shape == (len(p.X), 7)
    assert p.meta["inputs"] == list(names) and names[32:46:7] == ("q1", "dq_prev1")
    start = sample_scenario(dataset.SEED_START, FAMILIES["nominal"].space, robot_named("panda"))
    np.testing.assert_allclose(p.X[0, layout(7).q], start.q0, atol=1e-9)


def test_a_trained_models_card_names_its_arm_by_its_chain(tmp_path):
    """annvs-train writes the patterns' arm into the card: its name and chain hash, which the
    ANN law checks against the arm it is given (``tests/test_arm.py``)."""
    from annvs_learning import train

    data, model = tmp_path / "p.npz", tmp_path / "m.safetensors"
    assert dataset.main(["--episodes", "2", "--workers", "1", "--out", str(data),
                         "--no-progress"]) == 0
    train.main(["--data", str(data), "--out", str(model), "--epochs", "1", "--structure",
                "gain", "--no-progress"])
    card = json.loads(model.with_suffix(".json").read_text())
    assert card["robot"] == {"name": "puma560", "chain": robot_named("puma560").chain_hash}

"""The TensorBoard views: the error chart layout and a grid as an HParams experiment, read back from disk."""

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.plugins.custom_scalar import layout_pb2
from tensorboard.plugins.hparams import metadata as hparams_metadata
from torch.utils.tensorboard import SummaryWriter

from leakyrnn.tensorboard import (METRICS, write_error_layout, write_grid_experiment,
                                  write_grid_session)


def read(directory):
    events = EventAccumulator(str(directory), size_guidance={"tensors": 0, "scalars": 0})
    events.Reload()
    return events


def test_the_layout_draws_training_and_test_error_in_one_chart(tmp_path):
    with SummaryWriter(str(tmp_path)) as writer:
        write_error_layout(writer)
    layout = layout_pb2.Layout()
    layout.ParseFromString(read(tmp_path).Tensors("custom_scalars__config__")[0].tensor_proto.string_val[0])
    (category,) = layout.category
    (chart,) = category.chart
    assert chart.title == "training and test error" and list(chart.multiline.tag) == ["^error/"]


def test_a_grid_is_an_hparams_experiment_with_one_session_per_run(tmp_path):
    varied = {"lr": [0.3, 1], "optimizer": ["gd", "momentum"], "grad_threshold": [None, 10.0]}
    runs = [{"lr": 0.3, "optimizer": "gd", "grad_threshold": None},
            {"lr": 1, "optimizer": "momentum", "grad_threshold": 10.0}]
    for k, settings in enumerate(runs):
        write_grid_session(tmp_path / f"run{k}", varied, settings)
    write_grid_experiment(tmp_path / "run0", varied)

    assert not list(tmp_path.glob("events.*")), "the grid's folder is no run of its own"
    content = read(tmp_path / "run0").PluginTagToContent("hparams")[hparams_metadata.EXPERIMENT_TAG]
    experiment = hparams_metadata.parse_experiment_plugin_data(content)
    domains = {info.name: [value.WhichOneof("kind") and getattr(value, value.WhichOneof("kind"))
                           for value in info.domain_discrete.values] for info in experiment.hparam_infos}
    assert domains == {"lr": [0.3, 1.0], "optimizer": ["gd", "momentum"], "grad_threshold": ["None", "10.0"]}
    assert [info.name.tag for info in experiment.metric_infos] == list(METRICS) == ["error/train", "error/test"]

    run = read(tmp_path / "run1")
    start = hparams_metadata.parse_session_start_info_plugin_data(
        run.PluginTagToContent("hparams")[hparams_metadata.SESSION_START_INFO_TAG])
    assert start.hparams["lr"].number_value == 1.0 and start.hparams["optimizer"].string_value == "momentum"
    assert start.hparams["grad_threshold"].string_value == "10.0"
    assert run.Tags()["scalars"] == [], "a session adds no scalars: its metrics are the run's curves"

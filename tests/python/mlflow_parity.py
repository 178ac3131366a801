"""The real MLflow client against the API's router over a seeded store (api/src/tests.rs):
params as the experiment names them, metric histories with the times their values were
recorded, artifacts through MLflow's artifact routes, and the model registry's read side.
Prints "ok ..." on success.

usage: mlflow_parity.py BASE_URL RUN_ID OTHER_RUN_ID EXPECTED_GOLDEN_JSON TOKEN
"""
import json
import os
import sys
import tempfile
import urllib.error
import urllib.request

from mlflow.entities import ViewType
from mlflow.tracking import MlflowClient

url, run_id, other_id, golden_file, token = sys.argv[1:6]
# The client sends it as `Authorization: Bearer`; only the writes below need it.
os.environ["MLFLOW_TRACKING_TOKEN"] = token
client = MlflowClient(tracking_uri=url, registry_uri=url)

# 5: the experiment's own keys are params, as the lab writes them.
exp = client.get_experiment_by_name("st")
runs = client.search_runs([exp.experiment_id], filter_string="params.`lstm.epochs` = '3'")
assert sorted(r.info.run_id for r in runs) == sorted([run_id, other_id]), [r.info.run_id for r in runs]
assert client.search_runs([exp.experiment_id], filter_string="params.`lstm.epochs` = '4'") == []
run = client.get_run(run_id)
assert run.data.params["lstm.epochs"] == "3", run.data.params
assert run.data.params["lstm.schedule"] == "cosine", run.data.params

# 6: each value carries the time it was recorded.
history = client.get_metric_history(run_id, "train_loss/fold=PT1")
times = [m.timestamp for m in history]
assert len(times) == 3 and all(a < b for a, b in zip(times, times[1:])), times
assert times[0] >= run.info.start_time, (times, run.info.start_time)

# 7: artifacts through MLflow.
assert run.info.artifact_uri == f"mlflow-artifacts:/runs/{run_id}", run.info.artifact_uri
top = client.list_artifacts(run_id)
assert [(f.path, f.is_dir) for f in top] == [("forcefield", True), ("package", True)], top
package = {f.path: f for f in client.list_artifacts(run_id, "package")}
assert "package/golden.json" in package and not package["package/golden.json"].is_dir, package
assert package["package/golden.json"].file_size == os.path.getsize(golden_file)
plots = [f.path for f in client.list_artifacts(run_id, "forcefield/plots")]
assert plots == ["forcefield/plots/field.png", "forcefield/plots/field.svg"], plots
with tempfile.TemporaryDirectory() as dst:
    local = client.download_artifacts(run_id, "package/golden.json", dst)
    with open(local, "rb") as got, open(golden_file, "rb") as want:
        assert got.read() == want.read()
    folder = client.download_artifacts(run_id, "forcefield", dst)
    assert sorted(os.listdir(os.path.join(folder, "plots"))) == ["field.png", "field.svg"]

# 8: the registry's read side.
robot = client.get_model_version_by_alias("st", "robot")
assert (robot.version, robot.run_id, robot.status) == ("1", run_id, "READY"), robot
assert "robot" in robot.aliases, robot.aliases
assert robot.source == f"mlflow-artifacts:/runs/{run_id}/package", robot.source
model = client.get_registered_model("st")
assert model.aliases == {"robot": "1"}, model.aliases
assert client.get_model_version("st", "1").run_id == run_id
versions = client.search_model_versions("name = 'st'")
assert [v.version for v in versions] == ["1"], versions
assert client.search_model_versions("name = 'nosuch'") == []


# 9: MLflow's codes for what a client gets wrong.
def error_of(path, body=None):
    req = urllib.request.Request(url + path, data=None if body is None else json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json"})
    try:
        urllib.request.urlopen(req)
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())["error_code"]
    raise AssertionError(f"{path} answered 200")


assert error_of("/api/2.0/mlflow/runs/nope") == (404, "ENDPOINT_NOT_FOUND")
assert error_of("/api/2.0/mlflow/runs/search", {"experiment_ids": [exp.experiment_id], "filter_str": "x"}) == (
    400, "INVALID_PARAMETER_VALUE")
# 10: a run the lab can tidy: a note, a tag, a soft deletion and a restore.
client.set_tag(run_id, "mlflow.note.content", "the good one")
client.set_tag(run_id, "reviewed", "yes")
tags = client.get_run(run_id).data.tags
assert (tags["mlflow.note.content"], tags["reviewed"], tags["dyad.experiment"]) == ("the good one", "yes", "st"), tags
noted = client.search_runs([exp.experiment_id], filter_string="tags.reviewed = 'yes'")
assert [r.info.run_id for r in noted] == [run_id], noted
client.delete_tag(run_id, "reviewed")
assert "reviewed" not in client.get_run(run_id).data.tags
client.delete_run(other_id)
assert client.get_run(other_id).info.lifecycle_stage == "deleted"
active = [r.info.run_id for r in client.search_runs([exp.experiment_id])]
deleted = [r.info.run_id for r in client.search_runs([exp.experiment_id], run_view_type=ViewType.DELETED_ONLY)]
assert other_id not in active and run_id in active and deleted == [other_id], (active, deleted)
client.restore_run(other_id)
assert client.get_run(other_id).info.lifecycle_stage == "active"
both = client.search_runs([exp.experiment_id], run_view_type=ViewType.ALL)
assert {run_id, other_id} <= {r.info.run_id for r in both}
print(f"ok: params, {len(times)} timed points, {len(package)} package files, robot = version {robot.version}")

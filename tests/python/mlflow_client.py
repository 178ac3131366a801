"""The real MLflow client (mlflow-skinny) against `dyad serve`: list experiments, search runs by
metric and parameter, read a run and a metric's history. Prints "ok ..." on success.

usage: mlflow_client.py BASE_URL RUN_ID EXPERIMENT_NAME EPOCHS (the run's lstm.epochs)
"""
import sys

from mlflow.tracking import MlflowClient

url, run_id, name, epochs = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
client = MlflowClient(tracking_uri=url)

experiments = client.search_experiments()
by_name = {e.name: e for e in experiments}
assert name in by_name, [e.name for e in experiments]
exp = by_name[name]
assert client.get_experiment_by_name(name).experiment_id == exp.experiment_id
assert [e.name for e in client.search_experiments(filter_string=f"name = '{name}'")] == [name]
assert client.search_experiments(filter_string="name LIKE 'no-such-%'") == []

runs = client.search_runs(
    [exp.experiment_id],
    filter_string=f"metrics.position_rmse_deg < 100 AND params.`lstm_all.epochs` = '{epochs}'",
)
assert [r.info.run_id for r in runs] == [run_id], [r.info.run_id for r in runs]
assert client.search_runs([exp.experiment_id], filter_string="metrics.position_rmse_deg < 0") == []
ordered = client.search_runs([exp.experiment_id], order_by=["metrics.position_rmse_deg ASC"], max_results=1)
assert len(ordered) == 1

run = client.get_run(run_id)
assert run.info.status == "FINISHED", run.info.status
rmse = run.data.metrics["position_rmse_deg"]
assert 0 < rmse < 100, rmse
assert run.data.params["lstm_all.epochs"] == epochs, run.data.params
assert run.data.tags["dyad.experiment"] == name

history = client.get_metric_history(run_id, "st_train_loss/fold=all")
steps = [m.step for m in history]
assert len(steps) == int(epochs) and steps == sorted(steps), steps
print(f"ok: {len(experiments)} experiments, run {run_id} position rMSE {rmse:.3f} deg, {len(steps)} loss points")

//! The response schemas of the OpenAPI document (`components.schemas`): one per JSON answer a
//! route gives, named by `openapi::Route::response`. A test validates every route's real answer
//! against its schema (`tests/openapi_check.rs`), so a schema cannot drift from its handler.

use serde_json::{json, Map, Value};

fn r(name: &str) -> Value {
    json!({"$ref": format!("#/components/schemas/{name}")})
}

fn array(items: Value) -> Value {
    json!({"type": "array", "items": items})
}

/// A value of `ty` or `null`.
fn or_null(ty: &str) -> Value {
    json!({"type": [ty, "null"]})
}

fn t(ty: &str) -> Value {
    json!({"type": ty})
}

/// An object with these properties, all required but those in `optional`.
fn object(props: &[(&str, Value)], optional: &[&str]) -> Value {
    let required: Vec<&str> = props
        .iter()
        .map(|(k, _)| *k)
        .filter(|k| !optional.contains(k))
        .collect();
    let properties: Map<String, Value> = props.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    json!({"type": "object", "required": required, "properties": properties})
}

fn run_summary_props() -> Vec<(&'static str, Value)> {
    vec![
        ("id", t("integer")),
        ("experiment", t("string")),
        ("state", t("string")),
        ("created_at", t("string")),
        ("finished_at", or_null("string")),
        ("seconds", or_null("number")),
        ("git_commit", t("string")),
        ("resumes", t("integer")),
        (
            "jobs",
            object(
                &[
                    ("executed", t("integer")),
                    ("cached", t("integer")),
                    ("failed_or_skipped", t("integer")),
                ],
                &[],
            ),
        ),
        ("url", t("string")),
    ]
}

fn page_props(rows: &'static str, row: Value) -> Vec<(&'static str, Value)> {
    vec![
        (rows, array(row)),
        ("total", t("integer")),
        ("limit", t("integer")),
        ("offset", t("integer")),
        ("next_offset", or_null("integer")),
    ]
}

fn api_v1() -> Vec<(&'static str, Value)> {
    let mut detail = run_summary_props();
    detail.extend([
        ("provenance", or_null("object")),
        ("cancel_requested", t("boolean")),
        ("job_list", array(r("Job"))),
        (
            "links",
            object(
                &[
                    ("metrics", t("string")),
                    ("table", t("string")),
                    ("artifacts", t("string")),
                ],
                &[],
            ),
        ),
    ]);
    let mut metric_page = vec![("run", t("integer"))];
    metric_page.extend(page_props(
        "metrics",
        object(
            &[
                ("id", t("integer")),
                ("job", t("string")),
                ("key", t("string")),
                ("value", t("number")),
                ("step", or_null("integer")),
                ("labels", t("object")),
            ],
            &[],
        ),
    ));
    let table_row = object(
        &[
            ("fold", t("string")),
            ("position_deg", array(t("number"))),
            ("velocity_deg_s", array(t("number"))),
            ("position_mean", t("number")),
            ("position_std", t("number")),
            ("velocity_mean", t("number")),
            ("velocity_std", t("number")),
            ("position_floor_ratio", or_null("number")),
            ("velocity_floor_ratio", or_null("number")),
        ],
        &[],
    );
    let mean_std = json!({"type": ["object", "null"], "required": ["mean", "std"],
        "properties": {"mean": {"type": "number"}, "std": {"type": "number"}}});
    let by_rows = |rows_key: &'static str| {
        object(
            &[
                ("rows", array(r("TableRow"))),
                ("loo_position", r("MeanStd")),
                ("loo_velocity", r("MeanStd")),
                (rows_key, t("string")),
            ],
            &[],
        )
    };
    let closed_loop_row = object(
        &[
            ("patient", t("string")),
            ("controller", t("string")),
            ("gait_hip_deg", or_null("number")),
            ("gait_knee_deg", or_null("number")),
            ("gait_deg", or_null("number")),
            ("peak_knee_flexion_deg", array(or_null("number"))),
            ("hip_rom_deg", array(or_null("number"))),
            ("step_symmetry", or_null("number")),
            ("torque_rms_nm", or_null("number")),
            ("torque_peak_nm", or_null("number")),
            ("bounded", t("boolean")),
            ("settling_s", or_null("number")),
            ("events", t("object")),
        ],
        &[],
    );
    let version = object(
        &[
            ("name", t("string")),
            ("version", t("integer")),
            ("run", t("integer")),
            ("artifact_hash", t("string")),
            ("registered_by", t("string")),
            ("created_at", t("string")),
            (
                "golden",
                object(
                    &[
                        ("passed", t("boolean")),
                        ("max_abs_diff", or_null("number")),
                        ("message", t("string")),
                        ("checked_at", t("string")),
                    ],
                    &[],
                ),
            ),
            ("manifest", or_null("object")),
            ("manifest_error", or_null("string")),
        ],
        &[],
    );
    let deployment = object(
        &[
            ("id", t("integer")),
            ("model", t("string")),
            ("alias", t("string")),
            ("from_version", or_null("integer")),
            ("to_version", t("integer")),
            ("actor", t("string")),
            ("at", t("string")),
        ],
        &[],
    );
    let side = object(
        &[
            ("a", t("number")),
            ("b", t("number")),
            ("difference", t("number")),
        ],
        &[],
    );
    vec![
        (
            "Error",
            object(&[("error_code", t("string")), ("message", t("string"))], &[]),
        ),
        (
            "Health",
            object(
                &[
                    ("status", t("string")),
                    ("runs", t("integer")),
                    ("dyad_version", t("string")),
                    ("git_commit", t("string")),
                ],
                &[],
            ),
        ),
        (
            "Document",
            object(
                &[
                    ("openapi", t("string")),
                    ("info", t("object")),
                    ("paths", t("object")),
                    ("components", t("object")),
                ],
                &[],
            ),
        ),
        ("RunSummary", object(&run_summary_props(), &[])),
        ("RunDetail", object(&detail, &[])),
        ("RunPage", object(&page_props("runs", r("RunSummary")), &[])),
        (
            "Job",
            object(
                &[
                    ("name", t("string")),
                    ("stage", t("string")),
                    ("state", t("string")),
                    ("cache_hit", t("boolean")),
                    ("cache_key", t("string")),
                    ("attempts", t("integer")),
                    ("started_at", or_null("string")),
                    ("finished_at", or_null("string")),
                    ("seconds", or_null("number")),
                    ("stderr_tail", or_null("string")),
                ],
                &[],
            ),
        ),
        ("SweepList", object(&[("sweeps", array(r("Sweep")))], &[])),
        (
            "Sweep",
            object(
                &[
                    ("id", t("integer")),
                    ("name", t("string")),
                    ("mode", t("string")),
                    ("keys", array(t("string"))),
                    ("created_at", t("string")),
                    ("runs", array(t("integer"))),
                    ("states", t("object")),
                    ("links", t("object")),
                ],
                &[],
            ),
        ),
        (
            "SweepTable",
            object(
                &[
                    ("sweep", t("integer")),
                    ("name", t("string")),
                    ("mode", t("string")),
                    ("keys", array(t("string"))),
                    ("metric", t("string")),
                    (
                        "rows",
                        array(object(
                            &[
                                ("rank", t("integer")),
                                ("best", t("boolean")),
                                ("run", t("integer")),
                                ("state", t("string")),
                                ("values", t("object")),
                                ("all_position_deg", or_null("number")),
                                ("all_velocity_deg_s", or_null("number")),
                                ("job_seconds", t("number")),
                                ("folds", t("array")),
                                ("p_holm", or_null("number")),
                            ],
                            &[],
                        )),
                    ),
                    ("comparisons", t("integer")),
                    (
                        "stages",
                        array(object(
                            &[
                                ("stage", t("string")),
                                ("executed", t("integer")),
                                ("cached", t("integer")),
                                ("other", t("integer")),
                            ],
                            &[],
                        )),
                    ),
                ],
                &[],
            ),
        ),
        (
            "SweepCancelled",
            object(&[("id", t("integer")), ("runs", array(r("Cancelled")))], &[]),
        ),
        (
            "Cancelled",
            object(
                &[
                    ("id", t("integer")),
                    ("state", t("string")),
                    ("cancel_requested", t("boolean")),
                ],
                &["cancel_requested"],
            ),
        ),
        ("MetricPage", object(&metric_page, &[])),
        ("TableRow", table_row),
        ("MeanStd", mean_std),
        (
            "Table",
            object(
                &[
                    ("rows", array(r("TableRow"))),
                    ("loo_position", r("MeanStd")),
                    ("loo_velocity", r("MeanStd")),
                    ("noise_floor_position_deg", or_null("number")),
                    ("noise_floor_velocity_deg_s", or_null("number")),
                    ("baselines", array(by_rows("baseline"))),
                    (
                        "row_bands",
                        array(object(
                            &[
                                ("fold", t("string")),
                                ("rows", t("string")),
                                ("horizon", or_null("integer")),
                                ("position_deg", t("number")),
                                ("velocity_deg_s", t("number")),
                            ],
                            &[],
                        )),
                    ),
                    ("calibrated", array(by_rows("method"))),
                    ("calibrated_baselines", array(by_rows("baseline"))),
                    (
                        "identity",
                        array(object(&[("method", t("string")), ("row", r("TableRow"))], &[])),
                    ),
                ],
                &[],
            ),
        ),
        ("ClosedLoopRow", closed_loop_row),
        (
            "ClosedLoop",
            object(
                &[
                    ("noise_floor_deg", or_null("number")),
                    ("rows", array(r("ClosedLoopRow"))),
                    ("summary", array(r("ClosedLoopRow"))),
                ],
                &[],
            ),
        ),
        (
            "ArtifactList",
            object(
                &[
                    ("run", t("integer")),
                    (
                        "artifacts",
                        array(object(
                            &[
                                ("hash", t("string")),
                                ("job", t("string")),
                                ("fold", or_null("string")),
                                ("kind", t("string")),
                                ("bytes", t("integer")),
                                ("tar_url", t("string")),
                                (
                                    "files",
                                    array(object(
                                        &[
                                            ("path", t("string")),
                                            ("bytes", t("integer")),
                                            ("content_type", t("string")),
                                            ("url", t("string")),
                                        ],
                                        &[],
                                    )),
                                ),
                            ],
                            &[],
                        )),
                    ),
                ],
                &[],
            ),
        ),
        (
            "Comparison",
            object(
                &[
                    ("a", t("integer")),
                    ("b", t("integer")),
                    ("a_rows", t("string")),
                    ("b_rows", t("string")),
                    (
                        "folds",
                        array(object(
                            &[
                                ("fold", t("string")),
                                ("position_deg", side.clone()),
                                ("velocity_deg_s", side),
                            ],
                            &[],
                        )),
                    ),
                    ("only_in_a", array(t("string"))),
                    ("only_in_b", array(t("string"))),
                    ("test", t("object")),
                ],
                &[],
            ),
        ),
        (
            "ModelList",
            object(
                &[(
                    "models",
                    array(object(
                        &[
                            ("name", t("string")),
                            ("created_at", t("string")),
                            ("versions", t("integer")),
                            ("latest_version", or_null("integer")),
                        ],
                        &[],
                    )),
                )],
                &[],
            ),
        ),
        ("ModelVersion", version),
        (
            "Model",
            object(
                &[
                    ("name", t("string")),
                    ("created_at", t("string")),
                    ("versions", array(r("ModelVersion"))),
                    ("aliases", t("object")),
                ],
                &[],
            ),
        ),
        ("Deployment", deployment),
        (
            "Deployments",
            object(
                &[("model", t("string")), ("deployments", array(r("Deployment")))],
                &[],
            ),
        ),
        (
            "AliasSet",
            object(
                &[("deployment", r("Deployment")), ("version", r("ModelVersion"))],
                &[],
            ),
        ),
    ]
}

fn mlflow() -> Vec<(&'static str, Value)> {
    let kv = || array(object(&[("key", t("string")), ("value", t("string"))], &[]));
    let point = object(
        &[
            ("key", t("string")),
            ("value", t("number")),
            ("timestamp", t("integer")),
            ("step", t("integer")),
        ],
        &[],
    );
    let experiment = object(
        &[
            ("experiment_id", t("string")),
            ("name", t("string")),
            ("artifact_location", t("string")),
            ("lifecycle_stage", t("string")),
            ("creation_time", t("integer")),
            ("last_update_time", t("integer")),
            ("tags", kv()),
        ],
        &[],
    );
    let info = object(
        &[
            ("run_id", t("string")),
            ("run_uuid", t("string")),
            ("run_name", t("string")),
            ("experiment_id", t("string")),
            ("user_id", t("string")),
            ("status", t("string")),
            ("start_time", t("integer")),
            ("end_time", t("integer")),
            ("artifact_uri", t("string")),
            ("lifecycle_stage", t("string")),
        ],
        &["end_time"],
    );
    let run = object(
        &[
            ("info", info),
            (
                "data",
                object(
                    &[
                        ("metrics", array(r("MlflowMetric"))),
                        ("params", kv()),
                        ("tags", kv()),
                    ],
                    &[],
                ),
            ),
            ("inputs", t("object")),
        ],
        &[],
    );
    let version = object(
        &[
            ("name", t("string")),
            ("version", t("string")),
            ("creation_timestamp", t("integer")),
            ("last_updated_timestamp", t("integer")),
            ("user_id", t("string")),
            ("current_stage", t("string")),
            ("description", t("string")),
            ("source", t("string")),
            ("run_id", t("string")),
            ("status", t("string")),
            ("status_message", t("string")),
            ("tags", kv()),
            ("aliases", array(t("string"))),
        ],
        &[],
    );
    let token = || ("next_page_token", t("string"));
    vec![
        ("MlflowMetric", point),
        ("MlflowExperimentBody", experiment),
        (
            "MlflowExperiments",
            object(
                &[("experiments", array(r("MlflowExperimentBody"))), token()],
                &["next_page_token"],
            ),
        ),
        (
            "MlflowExperiment",
            object(&[("experiment", r("MlflowExperimentBody"))], &[]),
        ),
        ("MlflowRunBody", run),
        (
            "MlflowRuns",
            object(
                &[("runs", array(r("MlflowRunBody"))), token()],
                &["next_page_token"],
            ),
        ),
        ("MlflowRun", object(&[("run", r("MlflowRunBody"))], &[])),
        ("MlflowEmpty", t("object")),
        (
            "MlflowHistory",
            object(
                &[("metrics", array(r("MlflowMetric"))), token()],
                &["next_page_token"],
            ),
        ),
        ("MlflowModelVersion", version),
        (
            "MlflowRegisteredModel",
            object(
                &[(
                    "registered_model",
                    object(
                        &[
                            ("name", t("string")),
                            ("creation_timestamp", t("integer")),
                            ("last_updated_timestamp", t("integer")),
                            ("description", t("string")),
                            ("latest_versions", array(r("MlflowModelVersion"))),
                            (
                                "aliases",
                                array(object(&[("alias", t("string")), ("version", t("string"))], &[])),
                            ),
                            ("tags", kv()),
                        ],
                        &[],
                    ),
                )],
                &[],
            ),
        ),
        (
            "MlflowModelVersionOne",
            object(&[("model_version", r("MlflowModelVersion"))], &[]),
        ),
        (
            "MlflowModelVersions",
            object(
                &[("model_versions", array(r("MlflowModelVersion"))), token()],
                &["next_page_token"],
            ),
        ),
        (
            "MlflowLoggedModels",
            object(&[("models", array(t("object")))], &[]),
        ),
        (
            "MlflowArtifacts",
            object(
                &[(
                    "files",
                    array(object(
                        &[
                            ("path", t("string")),
                            ("is_dir", t("boolean")),
                            ("file_size", t("integer")),
                        ],
                        &["file_size"],
                    )),
                )],
                &[],
            ),
        ),
    ]
}

/// Every schema by name.
pub fn schemas() -> Value {
    let all: Map<String, Value> = api_v1()
        .into_iter()
        .chain(mlflow())
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    Value::Object(all)
}

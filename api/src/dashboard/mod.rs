//! The lab's dashboard in the browser (issue 24), served by `dyad serve` itself at `/`, behind
//! the same auth as the API: server-rendered HTML (maud, every value escaped) read from the same
//! store and the same table code as the API, so a page shows the API's numbers and reads without
//! JavaScript; a small script (`assets/dashboard.js`) keeps running runs live by polling the API
//! and makes the writes (register, move an alias, queue) as the API's own calls with the token
//! typed once a browser session. Pages: the runs (`/`), a run (`/runs/{id}`), compare two runs
//! (`/compare`), the models (`/models`, `/models/{name}`), the queue (`/queue`) and the sweeps
//! (`/sweeps`, `/sweeps/{id}`).

mod assets;
mod chart;
mod compare;
mod layout;
mod models;
mod queue;
mod run;
mod runs;
mod sweeps;

use crate::state::AppState;
use axum::routing::get;
use axum::Router;

/// The dashboard's routes, merged into [`crate::router`].
pub(crate) fn routes() -> Router<AppState> {
    Router::new()
        .route("/", get(runs::page))
        .route("/runs/{id}", get(run::page))
        .route("/compare", get(compare::page))
        .route("/models", get(models::list))
        .route("/models/{name}", get(models::model))
        .route("/queue", get(queue::page))
        .route("/sweeps", get(sweeps::list))
        .route("/sweeps/{id}", get(sweeps::sweep))
        .route("/dashboard.css", get(assets::css))
        .route("/dashboard.js", get(assets::js))
}

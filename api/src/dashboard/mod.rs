//! The lab's dashboard in the browser (issue 24), served by `dyad serve` itself at `/`, behind
//! the same auth as the API: server-rendered HTML (maud, every value escaped) read from the same
//! store and the same table code as the API, so a page shows the API's numbers and reads without
//! JavaScript; a small script (`assets/dashboard.js`) keeps running runs live by polling the API.
//! Pages so far: the runs list (`/`) and a run (`/runs/{id}`).

mod assets;
mod chart;
mod layout;
mod run;
mod runs;

use crate::state::AppState;
use axum::routing::get;
use axum::Router;

/// The dashboard's routes, merged into [`crate::router`].
pub(crate) fn routes() -> Router<AppState> {
    Router::new()
        .route("/", get(runs::page))
        .route("/runs/{id}", get(run::page))
        .route("/dashboard.css", get(assets::css))
        .route("/dashboard.js", get(assets::js))
}

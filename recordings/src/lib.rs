//! Recordings of a run's streams (MCAP and Rerun `.rrd`).
//!
//! Nothing lives here yet: the recorder node arrives with the recordings issue. The crate
//! exists now so that the workspace layout is the design card's and so that the Rerun SDK,
//! when it comes, is confined to this one crate.

//! Command-line words parsed through the serde names that graph files use, so that the
//! command line accepts exactly what a graph file does (a type's `#[serde(rename_all)]`).

use serde::de::{DeserializeOwned, IntoDeserializer, value::Error};

/// Parses `s` as one of `T`'s unit variants by its serde name; the error names the
/// accepted words: `unknown variant `busy`, expected one of `events`, `futex`, `spin``.
pub fn parse<T: DeserializeOwned>(s: &str) -> Result<T, String> {
    T::deserialize(IntoDeserializer::<Error>::into_deserializer(s)).map_err(|e| e.to_string())
}

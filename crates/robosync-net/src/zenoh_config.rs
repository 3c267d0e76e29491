//! One setter of a Zenoh configuration, shared by the transport (endpoints, scouting) and the
//! transport security (TLS files, access control): the error names the key and the value.

use crate::transport::TransportError;

/// Sets `key` of `config` to the JSON5 `value`; the error names both.
pub(crate) fn insert(
    config: &mut zenoh::Config,
    key: &str,
    value: &str,
) -> Result<(), TransportError> {
    config
        .insert_json5(key, value)
        .map_err(|e| TransportError::Config {
            key: key.into(),
            value: value.into(),
            message: e.to_string(),
        })
}

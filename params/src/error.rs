/// A parameter out of its range: the key (as the stage names it, without the experiment
/// file's section), the value given, and what to use instead.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("`{key}` = {value}: {fix}")]
pub struct ParamError {
    pub key: &'static str,
    pub value: String,
    pub fix: String,
}

impl ParamError {
    pub fn new(key: &'static str, value: impl ToString, fix: impl Into<String>) -> ParamError {
        ParamError {
            key,
            value: value.to_string(),
            fix: fix.into(),
        }
    }

    /// The key as the experiment file spells it: `segment.min_contact_s`.
    pub fn key_in(&self, section: &str) -> String {
        format!("{section}.{}", self.key)
    }
}

/// `Err` unless `ok`; a non-finite value is never ok.
pub(crate) fn finite(key: &'static str, v: f64, ok: bool, fix: &str) -> Result<(), ParamError> {
    if ok && v.is_finite() {
        Ok(())
    } else {
        Err(ParamError::new(key, v, fix))
    }
}

/// `Err` unless `n` is 1 or more.
pub(crate) fn at_least_one(key: &'static str, n: u64, fix: &str) -> Result<(), ParamError> {
    if n >= 1 {
        Ok(())
    } else {
        Err(ParamError::new(key, n, fix))
    }
}

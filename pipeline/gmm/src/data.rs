use crate::GmmError;

/// Checks that `rows` is a non-ragged table of finite numbers and returns its width.
/// `what` names the argument in the error ("data", "valid", "xs", ...).
pub(crate) fn check_rows(rows: &[Vec<f64>], what: &'static str) -> Result<usize, GmmError> {
    let Some(first) = rows.first() else {
        return Err(GmmError::Shape {
            what,
            problem: "no rows: pass at least one point".into(),
        });
    };
    let width = first.len();
    if width == 0 {
        return Err(GmmError::Shape {
            what,
            problem: "rows have 0 columns".into(),
        });
    }
    for (row, values) in rows.iter().enumerate() {
        if values.len() != width {
            return Err(GmmError::Shape {
                what,
                problem: format!("row 0 has {width} columns but row {row} has {}", values.len()),
            });
        }
        check_finite(values, what, row)?;
    }
    Ok(width)
}

pub(crate) fn check_finite(values: &[f64], what: &'static str, row: usize) -> Result<(), GmmError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(column) => Err(GmmError::NonFinite {
            what,
            row,
            column,
            value: values[column],
        }),
        None => Ok(()),
    }
}

//! The data column by column, the layout EM works in: each of its loops runs down one column,
//! long and contiguous, so the compiler vectorises it (row by row, the inner loops are only
//! `dims` long and EM spent most of its time in loop overhead).

pub(crate) struct Columns {
    points: usize,
    values: Vec<f64>,
}

impl Columns {
    /// `rows` must be non-empty and non-ragged (`check_rows`).
    pub(crate) fn from_rows(rows: &[Vec<f64>]) -> Self {
        let (points, dims) = (rows.len(), rows[0].len());
        let mut values = vec![0.0; points * dims];
        for (p, row) in rows.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                values[j * points + p] = *v;
            }
        }
        Self { points, values }
    }

    pub(crate) fn points(&self) -> usize {
        self.points
    }

    pub(crate) fn dims(&self) -> usize {
        self.values.len() / self.points
    }

    /// Column `j`: the `j`-th value of every point.
    pub(crate) fn column(&self, j: usize) -> &[f64] {
        &self.values[j * self.points..(j + 1) * self.points]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_hold_each_dimension_of_every_point() {
        let c = Columns::from_rows(&[vec![1.0, 2.0], vec![3.0, 4.0], vec![5.0, 6.0]]);
        assert_eq!((c.points(), c.dims()), (3, 2));
        assert_eq!(c.column(0), &[1.0, 3.0, 5.0]);
        assert_eq!(c.column(1), &[2.0, 4.0, 6.0]);
    }
}

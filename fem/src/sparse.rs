//! Symmetric sparse matrices in compressed columns.

use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use rayon::prelude::*;

/// A symmetric sparse matrix, both triangles stored, compressed columns.
#[derive(Debug, Clone, PartialEq)]
pub struct Csc {
    pub n: usize,
    pub col_ptr: Vec<usize>,
    pub row_idx: Vec<usize>,
    pub values: Vec<f64>,
}

impl Csc {
    pub(crate) fn from_columns(n: usize, columns: Vec<Vec<(u32, f64)>>) -> Csc {
        let nnz: usize = columns.iter().map(|c| c.len()).sum();
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(nnz);
        let mut values = Vec::with_capacity(nnz);
        col_ptr.push(0);
        for c in columns {
            for (i, v) in c {
                row_idx.push(i as usize);
                values.push(v);
            }
            col_ptr.push(row_idx.len());
        }
        Csc {
            n,
            col_ptr,
            row_idx,
            values,
        }
    }

    /// A symmetric matrix from (row, column, value) entries of both
    /// triangles, duplicates summed in the order given.
    pub fn from_triplets(n: usize, entries: &[(usize, usize, f64)]) -> Csc {
        let mut cols: Vec<Vec<(u32, f64)>> = vec![Vec::new(); n];
        for &(i, j, v) in entries {
            cols[j].push((i as u32, v));
        }
        let cols = cols
            .into_iter()
            .map(|mut c| {
                c.sort_by_key(|e| e.0);
                let mut out: Vec<(u32, f64)> = Vec::with_capacity(c.len());
                for (i, v) in c {
                    match out.last_mut() {
                        Some(last) if last.0 == i => last.1 += v,
                        _ => out.push((i, v)),
                    }
                }
                out
            })
            .collect();
        Csc::from_columns(n, cols)
    }

    /// A matrix of zeros on the pattern of the given entries (row, column;
    /// duplicates allowed).
    pub fn zeros_on(n: usize, entries: &[(u32, u32)]) -> Csc {
        let mut cols: Vec<Vec<u32>> = vec![Vec::new(); n];
        for &(i, j) in entries {
            cols[j as usize].push(i);
        }
        let cols = cols
            .into_iter()
            .map(|mut c| {
                c.sort_unstable();
                c.dedup();
                c.into_iter().map(|i| (i, 0.0)).collect()
            })
            .collect();
        Csc::from_columns(n, cols)
    }

    /// Add `v` to entry (row `i`, column `j`) of the matrix this one stores
    /// *transposed*: the entry is kept in column `i`, row `j`, so that
    /// [`Csc::mul_vec`] multiplies by the matrix itself also when it is not
    /// symmetric (a follower load's tangent). Returns false when the
    /// pattern has no such entry.
    pub fn add_transposed(&mut self, i: usize, j: usize, v: f64) -> bool {
        let r = self.col_ptr[i]..self.col_ptr[i + 1];
        match self.row_idx[r.clone()].binary_search(&j) {
            Ok(k) => {
                self.values[r.start + k] += v;
                true
            }
            Err(_) => false,
        }
    }

    /// Set every value to zero, keeping the pattern.
    pub fn clear(&mut self) {
        self.values.iter_mut().for_each(|v| *v = 0.0);
    }

    /// The symmetric part (A + Aᵀ)/2 on the same pattern (which must be
    /// symmetric).
    pub fn symmetric_part(&self) -> Csc {
        let mut out = self.clone();
        self.symmetric_part_into(&mut out);
        out
    }

    /// [`Csc::symmetric_part`] into `out`, a matrix of the same pattern
    /// (its values are overwritten; a matrix of another size is replaced).
    pub fn symmetric_part_into(&self, out: &mut Csc) {
        if out.n != self.n || out.col_ptr != self.col_ptr || out.row_idx != self.row_idx {
            *out = self.clone();
        } else {
            out.values.copy_from_slice(&self.values);
        }
        for j in 0..self.n {
            for k in self.col_ptr[j]..self.col_ptr[j + 1] {
                let i = self.row_idx[k];
                if i > j {
                    let r = self.col_ptr[i]..self.col_ptr[i + 1];
                    if let Ok(kk) = self.row_idx[r.clone()].binary_search(&j) {
                        let m = 0.5 * (self.values[k] + self.values[r.start + kk]);
                        out.values[k] = m;
                        out.values[r.start + kk] = m;
                    }
                }
            }
        }
    }

    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// self + s · other (same pattern required: both from one mesh).
    pub fn add_scaled(&self, s: f64, other: &Csc) -> Csc {
        assert_eq!(self.col_ptr, other.col_ptr, "patterns differ");
        Csc {
            values: self
                .values
                .iter()
                .zip(&other.values)
                .map(|(a, b)| a + s * b)
                .collect(),
            ..self.clone()
        }
    }

    /// s · self + diag(d), on self's pattern (which holds the diagonal).
    pub fn scaled_plus_diagonal(&self, s: f64, d: &[f64]) -> Csc {
        let mut values: Vec<f64> = self.values.iter().map(|v| s * v).collect();
        for j in 0..self.n {
            for k in self.col_ptr[j]..self.col_ptr[j + 1] {
                if self.row_idx[k] == j {
                    values[k] += d[j];
                }
            }
        }
        Csc {
            values,
            ..self.clone()
        }
    }

    /// y = A x (A symmetric: column j of A is row j).
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        y.par_iter_mut().enumerate().for_each(|(j, yj)| {
            let r = self.col_ptr[j]..self.col_ptr[j + 1];
            *yj = self.row_idx[r.clone()]
                .iter()
                .zip(&self.values[r])
                .map(|(&i, &v)| v * x[i])
                .sum();
        });
    }

    /// y1 = A x1 and y2 = A x2 in one pass over A (reading the matrix
    /// once for both).
    pub fn mul_vec2(&self, x1: &[f64], x2: &[f64], y1: &mut [f64], y2: &mut [f64]) {
        y1.par_iter_mut()
            .zip(y2.par_iter_mut())
            .enumerate()
            .with_min_len(1024)
            .for_each(|(j, (a, b))| {
                let r = self.col_ptr[j]..self.col_ptr[j + 1];
                let (mut s1, mut s2) = (0.0, 0.0);
                for (&i, &v) in self.row_idx[r.clone()].iter().zip(&self.values[r]) {
                    s1 += v * x1[i];
                    s2 += v * x2[i];
                }
                *a = s1;
                *b = s2;
            });
    }

    pub fn diagonal(&self) -> Vec<f64> {
        (0..self.n)
            .map(|j| {
                let r = self.col_ptr[j]..self.col_ptr[j + 1];
                self.row_idx[r.clone()]
                    .iter()
                    .zip(&self.values[r])
                    .find(|(&i, _)| i == j)
                    .map_or(0.0, |(_, &v)| v)
            })
            .collect()
    }

    pub(crate) fn as_faer(&self) -> SparseColMatRef<'_, usize, f64> {
        let sym = SymbolicSparseColMatRef::new_checked(
            self.n,
            self.n,
            &self.col_ptr,
            None,
            &self.row_idx,
        );
        SparseColMatRef::new(sym, &self.values)
    }
}

#[cfg(test)]
mod tests {
    use crate::P1;
    use gut_mesh::samples::annulus_tets;

    /// The two-vector product gives the bits of two single products.
    #[test]
    fn the_product_with_two_vectors_is_two_products() {
        let m = annulus_tets(1.0, 1.5, 3.0, 2, 12, 8);
        let k = P1::new(&m.vertices, &m.tets).unwrap().stiffness(None);
        let x1: Vec<f64> = (0..k.n).map(|i| (i as f64 * 0.37).sin()).collect();
        let x2: Vec<f64> = (0..k.n).map(|i| (i as f64 * 1.91).cos()).collect();
        let (mut a1, mut a2) = (vec![0.0; k.n], vec![0.0; k.n]);
        k.mul_vec(&x1, &mut a1);
        k.mul_vec(&x2, &mut a2);
        let (mut b1, mut b2) = (vec![1.0; k.n], vec![1.0; k.n]);
        k.mul_vec2(&x1, &x2, &mut b1, &mut b2);
        assert!(a1.iter().any(|v| v.abs() > 1e-3));
        assert_eq!(a1, b1);
        assert_eq!(a2, b2);
    }
}

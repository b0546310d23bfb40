//! Dense f32 matrices and vectors as the model format stores them: little-endian f32 bytes in a
//! MessagePack `bin`, column-major, with their shape beside them.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A dense column-major f32 matrix: entry (r, c) is `data[c * rows + r]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Matrix {
    /// Number of rows.
    pub rows: u32,
    /// Number of columns.
    pub cols: u32,
    /// The entries, column-major; `rows * cols` of them in a valid matrix.
    #[serde(with = "f32_bytes")]
    pub data: Vec<f32>,
}

impl Matrix {
    /// A rows x cols matrix of zeros.
    pub fn zeros(rows: usize, cols: usize) -> Matrix {
        Matrix { rows: rows as u32, cols: cols as u32, data: vec![0.0; rows * cols] }
    }

    /// A matrix from a function of (row, column).
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f32) -> Matrix {
        let mut m = Matrix::zeros(rows, cols);
        for c in 0..cols {
            for r in 0..rows {
                m.data[c * rows + r] = f(r, c);
            }
        }
        m
    }

    /// Number of rows as usize.
    pub fn n_rows(&self) -> usize {
        self.rows as usize
    }

    /// Number of columns as usize.
    pub fn n_cols(&self) -> usize {
        self.cols as usize
    }

    /// Entry (r, c); panics when out of range (only for validated matrices).
    pub fn get(&self, r: usize, c: usize) -> f32 {
        self.data[c * self.n_rows() + r]
    }

    /// Sets entry (r, c).
    pub fn set(&mut self, r: usize, c: usize, v: f32) {
        let rows = self.n_rows();
        self.data[c * rows + r] = v;
    }

    /// Column c as a slice.
    pub fn col(&self, c: usize) -> &[f32] {
        let rows = self.n_rows();
        &self.data[c * rows..(c + 1) * rows]
    }

    /// True when the data length matches the shape (without overflow).
    pub fn has_consistent_shape(&self) -> bool {
        (self.rows as u64) * (self.cols as u64) == self.data.len() as u64
    }
}

/// Serde adapter that stores a `Vec<f32>` as little-endian bytes (4 per value) in a MessagePack `bin`, and
/// as a plain array of numbers in human-readable formats (JSON), so the same types serve both.
pub mod f32_bytes {
    use super::*;

    /// Serializes the values as little-endian bytes (a number array when human-readable).
    pub fn serialize<S: Serializer>(values: &[f32], s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() {
            return values.serialize(s);
        }
        let mut bytes = Vec::with_capacity(values.len() * 4);
        for v in values {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        serde_bytes::Bytes::new(&bytes).serialize(s)
    }

    /// Deserializes little-endian bytes; fails when the length is not a multiple of 4.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        if d.is_human_readable() {
            return Vec::<f32>::deserialize(d);
        }
        let bytes = serde_bytes::ByteBuf::deserialize(d)?;
        if !bytes.len().is_multiple_of(4) {
            return Err(serde::de::Error::custom(format_args!(
                "f32 array of {} bytes is not a multiple of 4 bytes long",
                bytes.len()
            )));
        }
        Ok(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }
}

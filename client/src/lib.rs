//! gazeskin's client: downloads a reduced model once and animates it offline.
//!
//! Today this holds the per-frame CPU side the renderer will drive: a decoded model, its reduced evaluator
//! and the frame buffers (`e = W g` on the CPU; `u = u0 + U e` here as the reference for the vertex shader).
//! The wgpu renderer and the browser entry point arrive with the client issue.

#![deny(missing_docs)]

use gazeskin_shared::{FormatError, Gaze, ReducedEvaluator, SubjectModel, decode_model};

/// A model ready to animate: the decoded document and the per-frame buffers, allocated once.
#[derive(Debug)]
pub struct ModelPlayer {
    model: SubjectModel,
    evaluator: ReducedEvaluator,
    weights: Vec<f32>,
    positions: Vec<f32>,
}

impl ModelPlayer {
    /// Decodes a model document (as the server serves it) and prepares the buffers.
    pub fn from_bytes(bytes: &[u8]) -> Result<ModelPlayer, FormatError> {
        let model = decode_model(bytes)?;
        let evaluator = model.reduced_evaluator();
        let weights = vec![0.0; evaluator.n_components()];
        let positions = vec![0.0; evaluator.n_u()];
        Ok(ModelPlayer { model, evaluator, weights, positions })
    }

    /// The decoded model.
    pub fn model(&self) -> &SubjectModel {
        &self.model
    }

    /// Evaluates one frame: returns `e = W g` (the values the vertex shader receives as uniforms) and the skin
    /// positions u in modeling-camera coordinates (interleaved per vertex). Allocates nothing.
    pub fn frame(&mut self, g: &Gaze) -> (&[f32], &[f32]) {
        // The buffers were sized from the same evaluator, so the lengths always match.
        if self.evaluator.positions_into(g, &mut self.weights, &mut self.positions).is_err() {
            self.positions.fill(f32::NAN);
        }
        (&self.weights, &self.positions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazeskin_shared::{encode_model, synthetic};

    #[test]
    fn plays_a_downloaded_model() {
        let m = synthetic::model(200, 4, 19, 3).to_reduced();
        let mut p = ModelPlayer::from_bytes(&encode_model(&m).unwrap()).unwrap();
        let mut g = Gaze::ZERO;
        g.0[0] = 0.2;
        let expect = m.reduced_evaluator().positions(&g);
        let (e, u) = p.frame(&g);
        assert_eq!(e.len(), 4);
        assert_eq!(u, expect.as_slice());
        assert!(ModelPlayer::from_bytes(b"not a model").is_err());
    }
}

//! The last `WINDOW` samples of the 8 model features, oldest first when read out.

use dyad_torchscript::{FEATURES, WINDOW};

pub type Features = [f32; FEATURES];

#[derive(Clone, Debug)]
pub struct Ring {
    samples: Box<[Features; WINDOW]>,
    /// Index the next sample goes to.
    next: usize,
    len: usize,
}

impl Default for Ring {
    fn default() -> Self {
        Ring {
            samples: Box::new([[0.0; FEATURES]; WINDOW]),
            next: 0,
            len: 0,
        }
    }
}

impl Ring {
    pub fn push(&mut self, sample: Features) {
        self.samples[self.next] = sample;
        self.next = (self.next + 1) % WINDOW;
        self.len = (self.len + 1).min(WINDOW);
    }

    pub fn is_full(&self) -> bool {
        self.len == WINDOW
    }

    pub fn clear(&mut self) {
        self.len = 0;
        self.next = 0;
    }

    /// Writes the window row-major `(WINDOW, FEATURES)`, oldest sample first; `None` until full.
    pub fn window_into(&self, out: &mut Vec<f32>) -> Option<()> {
        if !self.is_full() {
            return None;
        }
        out.clear();
        for i in 0..WINDOW {
            out.extend_from_slice(&self.samples[(self.next + i) % WINDOW]);
        }
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_oldest_first_after_wrapping() {
        let mut r = Ring::default();
        let mut out = Vec::new();
        for i in 0..WINDOW - 1 {
            r.push([i as f32; FEATURES]);
        }
        assert!(r.window_into(&mut out).is_none(), "not full yet");
        for i in WINDOW - 1..WINDOW + 7 {
            r.push([i as f32; FEATURES]);
        }
        r.window_into(&mut out).unwrap();
        assert_eq!(out.len(), WINDOW * FEATURES);
        let firsts: Vec<f32> = out.chunks(FEATURES).map(|row| row[0]).collect();
        let expected: Vec<f32> = (7..WINDOW + 7).map(|i| i as f32).collect();
        assert_eq!(firsts, expected);
        r.clear();
        assert!(r.window_into(&mut out).is_none());
        for i in 0..WINDOW {
            r.push([i as f32; FEATURES]);
        }
        r.window_into(&mut out).unwrap();
        assert_eq!(out[0], 0.0, "a cleared ring starts over");
    }
}

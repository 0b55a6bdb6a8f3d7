//! Wheel speed from encoder angles: differenced over a sliding window, and the newest window
//! speed kept to predict (and unwrap) the ticks of the next read.

use std::collections::VecDeque;

/// The newest window speed of a wheel (a full window, or a refilling one while it is the tighter
/// bound), to predict the ticks of the next read.
#[derive(Clone, Copy, Debug)]
pub(super) struct SpeedRef {
    /// Speed, rad/s.
    pub(super) w: f64,
    /// Its quantization error bound, rad/s (one tick at each end of the window).
    pub(super) sigma: f64,
    /// Centre of its window, ns.
    pub(super) t_ns: u64,
}

/// Wheel speed differenced over a sliding window of decoded angles.
#[derive(Clone, Debug)]
pub(super) struct SpeedWindow {
    window_ns: u64,
    samples: VecDeque<(u64, f64)>,
}

impl SpeedWindow {
    pub(super) fn new(window_s: f64) -> Self {
        Self {
            window_ns: (window_s.max(0.0) * 1e9) as u64,
            samples: VecDeque::with_capacity(64),
        }
    }

    /// Adds a sample; the speed over the window, or `None` until there are two samples.
    pub(super) fn push(&mut self, t_ns: u64, angle: f64) -> Option<f64> {
        self.samples.push_back((t_ns, angle));
        // Keep the oldest sample that is still at least a window old, so the difference spans the
        // full window once there is enough history.
        while self.samples.len() > 2 && t_ns.saturating_sub(self.samples[1].0) >= self.window_ns {
            self.samples.pop_front();
        }
        let (t0, a0) = self.samples[0];
        let dt = t_ns.saturating_sub(t0) as f64 * 1e-9;
        (dt > 0.0).then(|| (angle - a0) / dt)
    }

    pub(super) fn clear(&mut self) {
        self.samples.clear();
    }

    /// True once the samples span a whole window.
    pub(super) fn full(&self) -> bool {
        self.span_ns() >= self.window_ns.max(1)
    }

    /// Time between the oldest and the newest sample, ns.
    pub(super) fn span_ns(&self) -> u64 {
        match (self.samples.front(), self.samples.back()) {
            (Some(a), Some(b)) => b.0.saturating_sub(a.0),
            _ => 0,
        }
    }
}

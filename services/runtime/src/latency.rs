//! Latency accounting: transport latency per input, processing time per cycle, end-to-end age
//! per output, each an HDR histogram over a window of about a second, summarized into a
//! [`LatencyReport`].

use hdrhistogram::Histogram;
use shared_types::msg::{
    write_str, LatencyReport, LatencyStats, TopicLatency, LATENCY_MAX_INPUTS, LATENCY_MAX_OUTPUTS,
};

/// One latency distribution over the current window.
pub struct Distribution {
    hist: Histogram<u64>,
}

impl Default for Distribution {
    fn default() -> Self {
        Self {
            // 1 ns .. 1 h, 3 significant digits; auto-resize never needed in that range.
            hist: Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("valid bounds"),
        }
    }
}

impl Distribution {
    /// Adds one sample in nanoseconds (clamped into the histogram's range).
    pub fn record(&mut self, ns: u64) {
        let _ = self.hist.record(ns.clamp(1, 3_600_000_000_000));
    }
    /// Count, p50, p99 and max.
    pub fn stats(&self) -> LatencyStats {
        if self.hist.is_empty() {
            return LatencyStats::default();
        }
        LatencyStats {
            count: self.hist.len(),
            p50_ns: self.hist.value_at_quantile(0.5),
            p99_ns: self.hist.value_at_quantile(0.99),
            max_ns: self.hist.max(),
        }
    }
    /// Starts a new window.
    pub fn reset(&mut self) {
        self.hist.reset();
    }
}

/// All distributions of one service.
#[derive(Default)]
pub struct LatencyBook {
    pub inputs: Vec<(String, Distribution)>,
    pub outputs: Vec<(String, Distribution)>,
    pub processing: Distribution,
}

impl LatencyBook {
    /// Registers an input topic and returns its slot.
    pub fn add_input(&mut self, topic: &str) -> usize {
        self.inputs
            .push((topic.to_string(), Distribution::default()));
        self.inputs.len() - 1
    }
    /// Registers an output topic and returns its slot.
    pub fn add_output(&mut self, topic: &str) -> usize {
        self.outputs
            .push((topic.to_string(), Distribution::default()));
        self.outputs.len() - 1
    }
    /// Writes the window's figures into `report` and starts a new window. Topics beyond the
    /// message capacity are left out (none of our services has that many).
    pub fn report_into(&mut self, report: &mut LatencyReport, window_ns: u64) {
        report.window_ns = window_ns;
        report.n_inputs = self.inputs.len().min(LATENCY_MAX_INPUTS) as u32;
        report.n_outputs = self.outputs.len().min(LATENCY_MAX_OUTPUTS) as u32;
        fill(&mut report.inputs, &mut self.inputs);
        fill(&mut report.outputs, &mut self.outputs);
        report.processing = self.processing.stats();
        self.processing.reset();
    }
}

fn fill(dst: &mut [TopicLatency], src: &mut [(String, Distribution)]) {
    for (d, (name, dist)) in dst.iter_mut().zip(src.iter_mut()) {
        write_str(&mut d.topic, name);
        d.stats = dist.stats();
        dist.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_within_the_histogram_precision() {
        let mut d = Distribution::default();
        for k in 1..=1000u64 {
            d.record(k * 1000);
        }
        let s = d.stats();
        assert_eq!(s.count, 1000);
        // 3 significant digits: within 0.1% of the exact quantile.
        assert!((s.p50_ns as f64 - 500_000.0).abs() <= 500.0, "{}", s.p50_ns);
        assert!((s.p99_ns as f64 - 990_000.0).abs() <= 990.0, "{}", s.p99_ns);
        assert!(
            (s.max_ns as f64 - 1_000_000.0).abs() <= 1000.0,
            "{}",
            s.max_ns
        );
        d.reset();
        assert_eq!(d.stats().count, 0);
    }

    #[test]
    fn report_names_topics_and_resets_the_window() {
        let mut b = LatencyBook::default();
        let i = b.add_input("scan");
        let o = b.add_output("pose");
        b.inputs[i].1.record(10_000);
        b.outputs[o].1.record(20_000);
        b.processing.record(5_000);
        let mut r: LatencyReport = bytemuck::Zeroable::zeroed();
        b.report_into(&mut r, 1_000_000_000);
        assert_eq!(shared_types::msg::read_str(&r.inputs[0].topic), "scan");
        assert_eq!(r.inputs[0].stats.count, 1);
        assert_eq!(r.outputs[0].stats.count, 1);
        assert_eq!(r.processing.count, 1);
        b.report_into(&mut r, 1_000_000_000);
        assert_eq!(r.inputs[0].stats.count, 0);
    }
}

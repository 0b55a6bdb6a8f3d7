//! `wheelchair trace`: where the time goes between a laser scan and the wheel command it caused.
//!
//! Every service publishes `Health` (10 Hz, with its cycle count) and a `LatencyReport` (1 Hz,
//! per-input transport, per-cycle processing and per-output end-to-end age percentiles over the
//! last window). [`TraceCollector`] gathers both for a while and turns them into one row per
//! service and hop: cycle rate, transport p50/p99 of each input, processing p50/p99, and the
//! end-to-end age p99 of each output. It also records the header of every pipeline message it
//! sees, so [`TraceCollector::chrome_trace`] can write a Chrome trace (Perfetto opens it) with one
//! track per service: a slice per message from its origin sensor time to its send time, and
//! counter tracks for the reported percentiles.
//!
//! Percentiles of different windows cannot be merged exactly. Rows report the median of the
//! windows' p50 and the largest window p99 (an upper bound of the p99 over the whole time), and
//! say how many windows they cover.

use shared_types::msg::{read_str, Header, Health, LatencyReport, LatencyStats, TopicLatency};
use std::collections::BTreeMap;

/// Percentile summary of one distribution over several report windows, microseconds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    /// Samples over all windows.
    pub count: u64,
    /// Median of the windows' p50.
    pub p50_us: f64,
    /// Largest window p99.
    pub p99_us: f64,
    /// Largest value seen.
    pub max_us: f64,
}

#[derive(Default)]
struct Acc {
    count: u64,
    p50: Vec<u64>,
    p99: u64,
    max: u64,
}

impl Acc {
    fn add(&mut self, s: &LatencyStats) {
        if s.count == 0 {
            return;
        }
        self.count += s.count;
        self.p50.push(s.p50_ns);
        self.p99 = self.p99.max(s.p99_ns);
        self.max = self.max.max(s.max_ns);
    }

    fn summary(&self) -> Summary {
        let mut p50 = self.p50.clone();
        p50.sort_unstable();
        Summary {
            count: self.count,
            p50_us: p50.get(p50.len() / 2).map_or(0.0, |&v| v as f64 * 1e-3),
            p99_us: self.p99 as f64 * 1e-3,
            max_us: self.max as f64 * 1e-3,
        }
    }
}

#[derive(Default)]
struct ServiceAcc {
    /// (sent_ns, cycles) of the first and last Health seen.
    first_health: Option<(u64, u64)>,
    last_health: Option<(u64, u64)>,
    windows: u32,
    inputs: BTreeMap<String, Acc>,
    processing: Acc,
    outputs: BTreeMap<String, Acc>,
    /// (time_ns, processing p99 ns, largest output age p99 ns) per report, for the counters.
    series: Vec<(u64, u64, u64)>,
}

/// One pipeline message as seen by the tracer: which service produced it on which topic.
#[derive(Clone, Debug, PartialEq)]
pub struct MessageEvent {
    /// Producing service.
    pub service: String,
    /// Topic name without namespace.
    pub topic: String,
    /// The message's header.
    pub header: Header,
}

/// One service's figures over the traced time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ServiceTrace {
    /// Service name.
    pub service: String,
    /// Cycles per second from the Health cycle counter (None: fewer than two Health messages).
    pub rate_hz: Option<f64>,
    /// Latency report windows covered.
    pub windows: u32,
    /// Transport latency per input topic (`sent_ns` to receipt).
    pub inputs: Vec<(String, Summary)>,
    /// Processing time per cycle.
    pub processing: Summary,
    /// End-to-end age per output topic (`origin_stamp_ns` to send).
    pub outputs: Vec<(String, Summary)>,
}

/// Gathers Health, LatencyReport and message headers; see the module doc.
#[derive(Default)]
pub struct TraceCollector {
    services: BTreeMap<String, ServiceAcc>,
    messages: Vec<MessageEvent>,
}

fn topic_entries(list: &[TopicLatency], n: u32) -> impl Iterator<Item = &TopicLatency> {
    list.iter().take((n as usize).min(list.len()))
}

impl TraceCollector {
    /// An empty collector.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one Health message (rate from the cycle counter).
    pub fn on_health(&mut self, h: &Health) {
        let name = read_str(&h.service).to_string();
        if name.is_empty() {
            return;
        }
        let acc = self.services.entry(name).or_default();
        let point = (h.header.sent_ns, h.cycles);
        if acc.first_health.is_none_or(|(_, c)| h.cycles < c) {
            // First sample, or the service restarted (its counter went back): start over.
            acc.first_health = Some(point);
        }
        acc.last_health = Some(point);
    }

    /// Adds one LatencyReport window.
    pub fn on_latency(&mut self, r: &LatencyReport) {
        let name = read_str(&r.service).to_string();
        if name.is_empty() {
            return;
        }
        let acc = self.services.entry(name).or_default();
        acc.windows += 1;
        for t in topic_entries(&r.inputs, r.n_inputs) {
            acc.inputs
                .entry(read_str(&t.topic).to_string())
                .or_default()
                .add(&t.stats);
        }
        acc.processing.add(&r.processing);
        let mut worst_age = 0;
        for t in topic_entries(&r.outputs, r.n_outputs) {
            acc.outputs
                .entry(read_str(&t.topic).to_string())
                .or_default()
                .add(&t.stats);
            worst_age = worst_age.max(t.stats.p99_ns);
        }
        acc.series
            .push((r.header.sent_ns, r.processing.p99_ns, worst_age));
    }

    /// Records one pipeline message for the Chrome trace.
    pub fn on_message(&mut self, service: &str, topic: &str, header: &Header) {
        if header.sent_ns == 0 {
            return;
        }
        self.messages.push(MessageEvent {
            service: service.to_string(),
            topic: topic.to_string(),
            header: *header,
        });
    }

    /// Messages recorded so far.
    pub fn messages(&self) -> &[MessageEvent] {
        &self.messages
    }

    /// One row per service that reported anything, in name order.
    pub fn rows(&self) -> Vec<ServiceTrace> {
        self.services
            .iter()
            .map(|(name, a)| {
                let rate_hz = match (a.first_health, a.last_health) {
                    (Some((t0, c0)), Some((t1, c1))) if t1 > t0 && c1 >= c0 => {
                        Some((c1 - c0) as f64 / ((t1 - t0) as f64 * 1e-9))
                    }
                    _ => None,
                };
                ServiceTrace {
                    service: name.clone(),
                    rate_hz,
                    windows: a.windows,
                    inputs: a
                        .inputs
                        .iter()
                        .map(|(k, v)| (k.clone(), v.summary()))
                        .collect(),
                    processing: a.processing.summary(),
                    outputs: a
                        .outputs
                        .iter()
                        .map(|(k, v)| (k.clone(), v.summary()))
                        .collect(),
                }
            })
            .collect()
    }

    /// The rows as JSON: `{"services": [{"service", "rate_hz", "windows", "inputs": [{"topic",
    /// "transport_p50_us", "transport_p99_us"}], "processing_p50_us", "processing_p99_us",
    /// "outputs": [{"topic", "e2e_age_p50_us", "e2e_age_p99_us"}]}]}`.
    pub fn json(&self) -> serde_json::Value {
        let r1 = |v: f64| (v * 10.0).round() / 10.0;
        let rows: Vec<_> = self
            .rows()
            .iter()
            .map(|s| {
                serde_json::json!({
                    "service": s.service,
                    "rate_hz": s.rate_hz.map(|v| (v * 100.0).round() / 100.0),
                    "windows": s.windows,
                    "inputs": s.inputs.iter().map(|(t, m)| serde_json::json!({
                        "topic": t, "count": m.count,
                        "transport_p50_us": r1(m.p50_us), "transport_p99_us": r1(m.p99_us),
                    })).collect::<Vec<_>>(),
                    "processing_p50_us": r1(s.processing.p50_us),
                    "processing_p99_us": r1(s.processing.p99_us),
                    "outputs": s.outputs.iter().map(|(t, m)| serde_json::json!({
                        "topic": t, "count": m.count,
                        "e2e_age_p50_us": r1(m.p50_us), "e2e_age_p99_us": r1(m.p99_us),
                    })).collect::<Vec<_>>(),
                })
            })
            .collect();
        serde_json::json!({ "services": rows })
    }

    /// The rows as a table for people, one line per service and one per hop.
    pub fn table(&self, seconds: f64) -> String {
        let mut out = format!(
            "trace over {seconds:.1} s (p50 = median of 1 s windows, p99 = worst window)\n\
             {:<11} {:>9}  {:<34} {:>10} {:>10}\n",
            "service", "rate", "hop", "p50", "p99"
        );
        let us = |v: f64| {
            if v >= 1000.0 {
                format!("{:.2} ms", v * 1e-3)
            } else {
                format!("{v:.0} µs")
            }
        };
        for s in self.rows() {
            let rate = s.rate_hz.map_or("-".into(), |r| format!("{r:.1} Hz"));
            out += &format!(
                "{:<11} {:>9}  {:<34} {:>10} {:>10}\n",
                s.service,
                rate,
                "processing",
                us(s.processing.p50_us),
                us(s.processing.p99_us)
            );
            for (t, m) in s.inputs.iter().filter(|(_, m)| m.count > 0) {
                out += &format!(
                    "{:<11} {:>9}  {:<34} {:>10} {:>10}\n",
                    "",
                    "",
                    format!("in  {t} (transport)"),
                    us(m.p50_us),
                    us(m.p99_us)
                );
            }
            for (t, m) in s.outputs.iter().filter(|(_, m)| m.count > 0) {
                out += &format!(
                    "{:<11} {:>9}  {:<34} {:>10} {:>10}\n",
                    "",
                    "",
                    format!("out {t} (e2e age)"),
                    us(m.p50_us),
                    us(m.p99_us)
                );
            }
        }
        out
    }

    /// A Chrome trace (`{"traceEvents": [...]}`, times in µs): one track (thread) per service,
    /// a complete event per recorded message spanning its origin sensor time to its send time,
    /// and counter events with each report window's processing p99 and output age p99.
    pub fn chrome_trace(&self) -> serde_json::Value {
        let mut names: Vec<&str> = self.services.keys().map(|s| s.as_str()).collect();
        for m in &self.messages {
            if !names.contains(&m.service.as_str()) {
                names.push(&m.service);
            }
        }
        names.sort_unstable();
        let t0 = self
            .messages
            .iter()
            .map(|m| m.header.origin_stamp_ns.min(m.header.sent_ns))
            .filter(|&t| t > 0)
            .chain(
                self.services
                    .values()
                    .flat_map(|a| a.series.iter().map(|p| p.0)),
            )
            .min()
            .unwrap_or(0);
        let us = |t: u64| t.saturating_sub(t0) as f64 * 1e-3;
        let tid = |name: &str| names.iter().position(|n| *n == name).unwrap_or(0) + 1;
        let mut ev = vec![serde_json::json!({
            "ph": "M", "name": "process_name", "pid": 1, "args": {"name": "wheelchair"}
        })];
        for n in &names {
            ev.push(serde_json::json!({
                "ph": "M", "name": "thread_name", "pid": 1, "tid": tid(n), "args": {"name": n}
            }));
        }
        for m in &self.messages {
            let h = &m.header;
            let start = if h.origin_stamp_ns > 0 && h.origin_stamp_ns <= h.sent_ns {
                h.origin_stamp_ns
            } else {
                h.sent_ns
            };
            ev.push(serde_json::json!({
                "ph": "X", "name": m.topic, "cat": "message", "pid": 1, "tid": tid(&m.service),
                "ts": us(start), "dur": (h.sent_ns - start) as f64 * 1e-3,
                "args": {"seq": h.seq, "origin_seq": h.origin_seq,
                         "age_us": (h.sent_ns - start) as f64 * 1e-3},
            }));
        }
        for (name, a) in &self.services {
            for &(t, proc_p99, age_p99) in &a.series {
                ev.push(serde_json::json!({
                    "ph": "C", "name": format!("{name} latency p99 (µs)"), "pid": 1,
                    "ts": us(t),
                    "args": {"processing": proc_p99 as f64 * 1e-3, "e2e_age": age_p99 as f64 * 1e-3},
                }));
            }
        }
        serde_json::json!({ "traceEvents": ev, "displayTimeUnit": "ms" })
    }
}

/// Nearest-rank percentile `q` (0..1) of `values` (ns), `NaN` when empty: the definition of the
/// mission report's e2e percentiles, shared with the pipeline benchmark.
pub fn percentile(values: &[u64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_unstable();
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1] as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::msg::write_str;

    fn stats(count: u64, p50: u64, p99: u64) -> LatencyStats {
        LatencyStats {
            count,
            p50_ns: p50,
            p99_ns: p99,
            max_ns: p99 + 1,
        }
    }

    fn report(svc: &str, t: u64, proc_p50: u64, age_p99: u64) -> LatencyReport {
        let mut r: LatencyReport = bytemuck::Zeroable::zeroed();
        write_str(&mut r.service, svc);
        r.header.sent_ns = t;
        r.n_inputs = 1;
        write_str(&mut r.inputs[0].topic, "scan");
        r.inputs[0].stats = stats(10, 30_000, 60_000);
        r.processing = stats(10, proc_p50, proc_p50 * 2);
        r.n_outputs = 1;
        write_str(&mut r.outputs[0].topic, "pose");
        r.outputs[0].stats = stats(10, age_p99 / 2, age_p99);
        r
    }

    fn health(svc: &str, t: u64, cycles: u64) -> Health {
        let mut h: Health = bytemuck::Zeroable::zeroed();
        write_str(&mut h.service, svc);
        h.header.sent_ns = t;
        h.cycles = cycles;
        h
    }

    #[test]
    fn rate_comes_from_the_cycle_counter_and_restarts_start_over() {
        let mut c = TraceCollector::new();
        c.on_health(&health("localizer", 1_000_000_000, 100));
        c.on_health(&health("localizer", 3_000_000_000, 120));
        assert_eq!(c.rows()[0].rate_hz, Some(10.0));
        // A restart resets the counter: the rate is measured from the new start.
        c.on_health(&health("localizer", 4_000_000_000, 2));
        c.on_health(&health("localizer", 5_000_000_000, 12));
        assert_eq!(c.rows()[0].rate_hz, Some(10.0));
    }

    #[test]
    fn windows_merge_to_median_p50_and_worst_p99() {
        let mut c = TraceCollector::new();
        for (k, p50) in [1_000u64, 5_000, 2_000].into_iter().enumerate() {
            c.on_latency(&report(
                "localizer",
                k as u64 * 1_000_000_000,
                p50,
                4_000_000,
            ));
        }
        c.on_latency(&report("localizer", 4_000_000_000, 3_000, 9_000_000));
        let r = &c.rows()[0];
        assert_eq!(r.windows, 4);
        // p50 of windows sorted [1, 2, 3, 5] µs: the upper median, 3 µs.
        assert_eq!(r.processing.p50_us, 3.0);
        assert_eq!(r.processing.p99_us, 10.0);
        assert_eq!(r.outputs[0].0, "pose");
        assert_eq!(r.outputs[0].1.p99_us, 9000.0);
        assert_eq!(r.inputs[0].1.count, 40);
        let j = c.json();
        assert_eq!(j["services"][0]["outputs"][0]["e2e_age_p99_us"], 9000.0);
        assert!(c.table(4.0).contains("out pose (e2e age)"));
    }

    #[test]
    fn chrome_trace_has_a_track_per_service_and_a_slice_per_message() {
        let mut c = TraceCollector::new();
        c.on_latency(&report("controller", 2_000_000, 1_000, 5_000));
        let h = Header {
            seq: 7,
            stamp_ns: 1_000_000,
            sent_ns: 1_500_000,
            origin_stamp_ns: 1_000_000,
            origin_seq: 3,
        };
        c.on_message("localizer", "pose", &h);
        let t = c.chrome_trace();
        let ev = t["traceEvents"].as_array().unwrap();
        let tracks: Vec<_> = ev
            .iter()
            .filter(|e| e["name"] == "thread_name")
            .map(|e| e["args"]["name"].as_str().unwrap())
            .collect();
        assert_eq!(tracks, ["controller", "localizer"]);
        let slice = ev.iter().find(|e| e["ph"] == "X").unwrap();
        assert_eq!(slice["dur"], 500.0);
        assert_eq!(slice["ts"], 0.0);
        assert_eq!(slice["tid"], 2);
        assert!(ev.iter().any(|e| e["ph"] == "C"));
    }
}

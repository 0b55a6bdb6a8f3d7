//! `wheelchair-actuator`: the wheel-speed loop between the controller's wheel commands and the
//! motor boards (serial, or the simulated ones in `wheelchair-world`). Thin wiring; the loop, the
//! deadman and the board protocol live in the library (see its crate doc).

use anyhow::Context;
use clap::{Parser, Subcommand};
use shared_types::msg::ServiceState;
use shared_types::time::monotonic_ns;
use shared_types::{topics, EncoderTicks, MotorDrive, MotorState, Odometry, WheelCommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_actuator::config::ActuatorConfig;
use wheelchair_actuator::counters as c;
use wheelchair_actuator::serial::{
    DeviceOpener, EncoderSample, Exchange, LinkCounters, SerialBoards,
};
use wheelchair_actuator::wheel_loop::WheelLoop;
use wheelchair_actuator::{design_report, Backend};
use wheelchair_runtime::config::load_section;
use wheelchair_runtime::{
    exit_code, Cycle, Flow, Publisher, Runtime, Subscriber, UsageError, Wake,
};

const SERVICE: &str = "actuator";

/// Wheel-speed loop of the wheelchair: PI per wheel, deadman, odometry, motor boards.
#[derive(Parser)]
#[command(name = "wheelchair-actuator", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the loop: WheelCommand in; Odometry, MotorState out; drive the boards.
    Run {
        /// Config file with an [actuator] section (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Backend: serial[:DEVICE] (the motor boards) or sim (wheelchair-world's boards over
        /// MotorDrive / EncoderTicks). Default: [actuator] backend.
        #[arg(long)]
        backend: Option<Backend>,
    },
    /// Check a config file: exit 0, or 2 with one line naming the file and key.
    CheckConfig {
        /// Config file to check.
        #[arg(long)]
        config: PathBuf,
    },
    /// Commissioning and tests: publish a constant WheelCommand at 50 Hz until SIGTERM/SIGINT
    /// (a stand-in for the controller, e.g. to jog the wheels on a stand).
    Jog {
        /// Left and right wheel speed, rad/s, e.g. `--omega 1.0,1.0`.
        #[arg(
            long,
            value_delimiter = ',',
            allow_hyphen_values = true,
            required = true
        )]
        omega: Vec<f64>,
        /// Publication rate, Hz.
        #[arg(long, default_value_t = 50.0)]
        rate_hz: f64,
    },
    /// Print the PI design: the seed's (open-loop poles, Kp, Ti, period, and rise and settling
    /// times measured on a simulated step of the discretized loop) and the gains the loop runs.
    Design {
        /// Config file for [actuator.chair] (default: the seed's motor, the default chair).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print JSON: {"open_loop_poles", "kp", "ti_s", "sample_period_s", "rise_time_s",
        /// "settling_time_s", ..., "loop": {...}}.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let program = "wheelchair-actuator";
    exit_code(
        program,
        match cli.cmd {
            Cmd::Run { config, backend } => run(config.as_deref(), backend),
            Cmd::CheckConfig { config } => load(Some(&config)).map(|cfg| {
                println!(
                    "{}: [actuator] ok (backend {})",
                    config.display(),
                    cfg.backend
                );
            }),
            Cmd::Design { config, json } => design(config.as_deref(), json),
            Cmd::Jog { omega, rate_hz } => jog(&omega, rate_hz),
        },
    )
}

fn jog(omega: &[f64], rate_hz: f64) -> anyhow::Result<()> {
    let [l, r] = omega else {
        return Err(UsageError("--omega takes two speeds: LEFT,RIGHT".into()).into());
    };
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
        return Err(UsageError(format!("--rate-hz {rate_hz}: must be in (0, 1000]")).into());
    }
    let rt = Runtime::new("actuator_jog")?;
    let out = rt.publisher(&topics::WHEEL_COMMAND)?;
    let cmd = WheelCommand {
        omega: [*l, *r],
        ..Default::default()
    };
    rt.run(
        Cycle::every(Duration::from_secs_f64(1.0 / rate_hz)),
        |wake| {
            if wake == Wake::Tick {
                out.send_copy(None, monotonic_ns(), &cmd)?;
            }
            Ok(Flow::Continue)
        },
    )
}

fn load(path: Option<&Path>) -> anyhow::Result<ActuatorConfig> {
    let cfg: ActuatorConfig = load_section(path, SERVICE)?;
    let name = path.map_or("<defaults>".to_string(), |p| p.display().to_string());
    cfg.loop_config()
        .map_err(|e| UsageError(format!("config {name}: {e}")))?;
    cfg.backend
        .parse::<Backend>()
        .map_err(|e| UsageError(format!("config {name}: [actuator] backend: {e}")))?;
    Ok(cfg)
}

fn design(path: Option<&Path>, json: bool) -> anyhow::Result<()> {
    let cfg = load(path)?;
    let r = design_report(&cfg)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!(
            "seed design: open-loop poles {:.4} {:.4} rad/s, Kp {:.4} V/(rad/s), Ti {:.5} s, T {:.5} s, \
             rise {:.4} s, settling {:.4} s (measured on the discretized loop)",
            r.open_loop_poles[0], r.open_loop_poles[1], r.kp, r.ti_s, r.sample_period_s, r.rise_time_s, r.settling_time_s
        );
        println!(
            "loop ({}): Kp {:.3} V/(rad/s), Ti {:.4} s, T {:.5} s",
            r.running.gains, r.running.kp, r.running.ti_s, r.running.period_s
        );
    }
    Ok(())
}

/// The boards behind one of the two backends. Both are driven the same way each period:
/// `receive` (the newest encoder counters), then `send` (the drive voltages).
enum Boards {
    Sim(Box<SimBoards>),
    Serial(Box<SerialBoards<DeviceOpener>>),
}

/// wheelchair-world's simulated boards: MotorDrive out, EncoderTicks in.
struct SimBoards {
    drive: Publisher<MotorDrive>,
    ticks: Subscriber<EncoderTicks>,
    last_ns: u64,
    counters: LinkCounters,
    down: bool,
}

impl Boards {
    fn receive(
        &mut self,
        now_ns: u64,
        reply_timeout_ns: u64,
        link_timeout_ns: u64,
    ) -> anyhow::Result<Exchange> {
        match self {
            Boards::Serial(b) => Ok(b.receive(now_ns)),
            Boards::Sim(sim) => {
                let SimBoards {
                    ticks,
                    last_ns,
                    counters,
                    down,
                    ..
                } = &mut **sim;
                let mut ex = Exchange::default();
                if let Some(t) = ticks.latest()? {
                    // The world stamps each read with its (monotonic) read time: that is the time
                    // of the counter, however old (a stale report stamped with its receive time
                    // was differenced over the wrong interval: the recorded runaways). The
                    // receive time only for a stamp from another clock (0 or in the future).
                    let stamp = t.header().stamp_ns;
                    let at = if stamp != 0 && stamp <= now_ns {
                        stamp
                    } else {
                        t.received_ns
                    };
                    ex.sample = Some(EncoderSample {
                        counters: t.counter,
                        received_ns: t.received_ns,
                        read_ns: at,
                    });
                    counters.reports += 1;
                    *last_ns = now_ns;
                    if *down {
                        *down = false;
                        counters.reconnects += 1;
                        ex.reconnected = true;
                    }
                } else if *last_ns != 0 {
                    let age = now_ns.saturating_sub(*last_ns);
                    if age > reply_timeout_ns {
                        counters.timeouts += 1;
                    }
                    if age > link_timeout_ns && !*down {
                        *down = true;
                        counters.disconnects += 1;
                        tracing::warn!(
                            "no EncoderTicks from wheelchair-world for {} ms",
                            age / 1_000_000
                        );
                    }
                }
                ex.down = *down;
                Ok(ex)
            }
        }
    }

    /// Sends the drive voltages; `brake` asks the simulated boards to hold the parking brakes
    /// (the serial boards brake on their own when stopped or when their watchdog trips).
    fn send(&mut self, volts: [f64; 2], brake: bool, now_ns: u64) -> anyhow::Result<()> {
        match self {
            Boards::Serial(b) => {
                b.send(volts, now_ns);
                Ok(())
            }
            Boards::Sim(sim) => sim.drive.publish(None, now_ns, |m| {
                m.voltage = volts;
                m.brake = brake as u8;
                m._pad = [0; 7];
            }),
        }
    }

    /// Final zero: 0 V, and on the serial boards a Stop frame.
    fn stop(&mut self, now_ns: u64) {
        if let Err(e) = self.send([0.0; 2], true, now_ns) {
            tracing::warn!("final 0 V: {e:#}");
        }
        if let Boards::Serial(b) = self {
            match b.stop() {
                Ok(()) => tracing::info!("Stop frame sent"),
                Err(e) => tracing::warn!("Stop frame not sent: {e}"),
            }
        }
    }

    fn counters(&self) -> LinkCounters {
        match self {
            Boards::Serial(b) => b.counters,
            Boards::Sim(sim) => sim.counters,
        }
    }

    fn is_down(&self) -> bool {
        match self {
            Boards::Serial(b) => !b.is_up(),
            Boards::Sim(sim) => sim.down,
        }
    }
}

/// Everything the loop callback needs.
struct Service {
    lp: WheelLoop,
    boards: Boards,
    cmds: Subscriber<WheelCommand>,
    odom_pub: Publisher<Odometry>,
    state_pub: Publisher<MotorState>,
    previous: Option<Subscriber<MotorState>>,
    previous_state: Option<(u64, [f64; 2])>,
    takeover_at_ns: u64,
    takeover_max_age_ns: u64,
    started: bool,
    next_odom_ns: u64,
    next_state_ns: u64,
    odom_period_ns: u64,
    state_period_ns: u64,
    reply_timeout_ns: u64,
    link_timeout_ns: u64,
    last_read_ns: u64,
    /// The latched wheel fault has been logged.
    fault_logged: bool,
}

impl Service {
    /// One loop period at `now_ns`.
    fn period(&mut self, now_ns: u64) -> anyhow::Result<()> {
        while let Some(cmd) = self.cmds.take()? {
            self.lp
                .on_command_from(&cmd, cmd.publisher_id(), cmd.received_ns);
        }
        let ex = self
            .boards
            .receive(now_ns, self.reply_timeout_ns, self.link_timeout_ns)?;
        if ex.reconnected && self.started {
            self.lp.boards_restarted();
        }
        if let Some(s) = ex.sample {
            self.lp.on_encoders(s.counters, s.read_ns);
            self.last_read_ns = s.read_ns;
        }
        if !self.started {
            // Take-over window: read the encoders (and the previous actuator's last MotorState)
            // for one speed window without driving, then continue from what the boards apply.
            if let Some(prev) = &self.previous {
                if let Some(m) = prev.latest()? {
                    self.previous_state = Some((
                        m.header().sent_ns,
                        [m.wheels[0].voltage, m.wheels[1].voltage],
                    ));
                }
            }
            // Never drive without a measured speed: wait for a full window of encoder reads.
            if now_ns < self.takeover_at_ns || ex.down || !self.lp.speed_ready() {
                if let Boards::Serial(b) = &mut self.boards {
                    if !ex.down {
                        b.request_encoders(now_ns);
                    }
                }
                return Ok(());
            }
            let volts = match self.previous_state {
                Some((sent, v)) if now_ns.saturating_sub(sent) < self.takeover_max_age_ns => v,
                _ => [0.0; 2],
            };
            self.lp.take_over(volts, now_ns);
            tracing::info!(
                volts = ?volts, speeds = ?self.lp.odometry().wheel_speed, setpoint = ?self.lp.setpoint(),
                "taking over the boards"
            );
            self.previous = None;
            self.started = true;
        }
        let volts = self.lp.control(now_ns);
        let fault = self.lp.fault();
        if let (Some(f), false) = (fault, self.fault_logged) {
            tracing::error!("{f}");
            self.fault_logged = true;
        }
        if !ex.down && !ex.reconnected {
            // Any hold (start-up, deadman, stop request, shutdown) and a wheel fault engage
            // the brakes.
            let brake = self.lp.deadman.hold_reason().is_some() || fault.is_some();
            self.boards.send(volts, brake, now_ns)?;
        }
        self.publish(now_ns)
    }

    fn publish(&mut self, now_ns: u64) -> anyhow::Result<()> {
        let stamp = if self.last_read_ns != 0 {
            self.last_read_ns
        } else {
            now_ns
        };
        if now_ns >= self.next_odom_ns {
            self.next_odom_ns = next_due(self.next_odom_ns, self.odom_period_ns, now_ns);
            let lp = &self.lp;
            self.odom_pub
                .publish(None, stamp, |m| lp.fill_odometry(m))?;
        }
        if now_ns >= self.next_state_ns {
            self.next_state_ns = next_due(self.next_state_ns, self.state_period_ns, now_ns);
            let lp = &self.lp;
            self.state_pub
                .publish(None, stamp, |m| lp.fill_motor_state(m))?;
        }
        Ok(())
    }

    fn report(&self, rt: &Runtime) {
        let d = self.lp.deadman.counters;
        let l = self.boards.counters();
        let g = self.lp.counters;
        rt.set_counter(c::COMMANDS_ACCEPTED, d.accepted);
        rt.set_counter(c::COMMANDS_REJECTED, d.rejected);
        rt.set_counter(c::DEADMAN_ACTIVATIONS, d.activations);
        rt.set_counter(c::SETPOINTS_CLAMPED, d.clamped);
        rt.set_counter(c::REPLY_TIMEOUTS, l.timeouts);
        rt.set_counter(
            c::BAD_REPLIES,
            l.garbled + l.late + g.encoder_gaps + g.implausible_reads,
        );
        rt.set_counter(c::LINK_DOWNS, l.disconnects);
        rt.set_counter(c::SPEED_HOLDS, g.speed_holds);
        rt.set_errors(
            d.rejected
                + d.foreign
                + l.timeouts
                + l.garbled
                + l.late
                + l.disconnects
                + g.encoder_gaps
                + g.implausible_reads
                + self.lp.fault().is_some() as u64,
        );
        let down = self.boards.is_down();
        let fault = self.lp.fault();
        rt.set_state(if down || fault.is_some() {
            ServiceState::Degraded
        } else {
            ServiceState::Running
        });
        let hold = match self.lp.deadman.hold_reason() {
            None => "following",
            Some(wheelchair_actuator::deadman::HoldReason::StartUp) => "waiting for commands",
            Some(wheelchair_actuator::deadman::HoldReason::Silence) => "deadman",
            Some(wheelchair_actuator::deadman::HoldReason::StopRequested) => "stop",
            Some(wheelchair_actuator::deadman::HoldReason::Shutdown) => "shutdown",
        };
        let v = self.lp.volts();
        let fault = fault.map_or(String::new(), |f| format!("{f}; "));
        rt.set_text(&format!(
            "{fault}{hold}; boards {}; {:+.1} V {:+.1} V; gaps {}/{}/{} rc {} foreign {}",
            if down { "DOWN" } else { "up" },
            v[0],
            v[1],
            g.encoder_gaps,
            g.gaps_bridged,
            g.implausible_reads,
            l.reconnects,
            d.foreign,
        ));
    }
}

fn next_due(due: u64, period: u64, now: u64) -> u64 {
    let next = due + period;
    if next <= now {
        now + period // fell behind: no burst of catch-up publications
    } else {
        next
    }
}

fn run(path: Option<&Path>, backend: Option<Backend>) -> anyhow::Result<()> {
    let cfg = load(path)?;
    let backend = match backend {
        Some(b) => b,
        None => cfg.backend.parse::<Backend>().map_err(UsageError)?,
    };
    let loop_cfg = cfg.loop_config().map_err(|e| UsageError(e.to_string()))?;
    let period = Duration::from_secs_f64(loop_cfg.gains.period_s);
    let rt = Runtime::new(SERVICE)?;
    if let Err(e) = wheelchair_actuator::sched::tight_timers() {
        tracing::warn!(error = %e, "cannot set the timer slack; default wake-up slack");
    }
    if cfg.realtime_priority > 0 {
        set_realtime(cfg.realtime_priority);
    }
    // The previous actuator's last MotorState (history 1) before our own publisher exists.
    let previous = rt.subscriber(&topics::MOTOR_STATE)?;
    let cmds = rt.subscriber(&topics::WHEEL_COMMAND)?;
    let odom_pub = rt.publisher(&topics::ODOMETRY)?;
    let state_pub = rt.publisher(&topics::MOTOR_STATE)?;
    let boards = match &backend {
        Backend::Sim => Boards::Sim(Box::new(SimBoards {
            drive: rt.publisher(&topics::MOTOR_DRIVE)?,
            ticks: rt.subscriber(&topics::ENCODER_TICKS)?,
            last_ns: 0,
            counters: LinkCounters::default(),
            down: false,
        })),
        Backend::Serial(dev) => {
            let mut s = cfg.serial.clone();
            if let Some(d) = dev {
                s.output_port = d.clone();
            }
            tracing::info!(port = %s.output_port, baud = s.baud, "serial motor boards");
            Boards::Serial(Box::new(SerialBoards::new(s.clone(), DeviceOpener::new(s))))
        }
    };
    tracing::info!(
        backend = %backend, kp = loop_cfg.gains.kp, ti_s = loop_cfg.gains.ti_s,
        period_ms = loop_cfg.gains.period_s * 1e3, "wheel loop"
    );
    let s_ns = |s: f64| (s * 1e9) as u64;
    let start = monotonic_ns();
    let mut svc = Service {
        lp: WheelLoop::new(loop_cfg),
        boards,
        cmds,
        odom_pub,
        state_pub,
        previous: Some(previous),
        previous_state: None,
        takeover_at_ns: start + s_ns(cfg.speed_window_s) + 2 * period.as_nanos() as u64,
        takeover_max_age_ns: s_ns(cfg.takeover_max_age_s),
        started: false,
        next_odom_ns: start,
        next_state_ns: start,
        odom_period_ns: s_ns(1.0 / cfg.odometry_rate_hz),
        state_period_ns: s_ns(1.0 / cfg.motor_state_rate_hz),
        reply_timeout_ns: s_ns(cfg.serial.reply_timeout_s).max(3 * period.as_nanos() as u64),
        link_timeout_ns: s_ns(cfg.serial.link_timeout_s),
        last_read_ns: 0,
        fault_logged: false,
    };
    let mut n = 0u64;
    let result = rt.run(Cycle::every(period), |wake| {
        if wake == Wake::Tick {
            svc.period(monotonic_ns())?;
            n += 1;
            if n.is_multiple_of(25) {
                svc.report(&rt);
            }
            if n.is_multiple_of(500) {
                tracing::debug!(
                    setpoint = ?svc.lp.setpoint(), speed = ?svc.lp.odometry().wheel_speed,
                    volts = ?svc.lp.volts(), deadman = ?svc.lp.deadman.counters, link = ?svc.boards.counters(),
                    "status"
                );
            }
        }
        Ok(Flow::Continue)
    });
    // SIGTERM / SIGINT (or an error): brake under closed loop, then 0 V and a Stop frame.
    rt.set_state(ServiceState::Stopping);
    let t0 = monotonic_ns();
    svc.lp.shutdown(t0);
    svc.started = true;
    let deadline = t0 + s_ns(cfg.shutdown_brake_s);
    let mut next = t0;
    loop {
        let now = monotonic_ns();
        if now >= deadline {
            break;
        }
        if let Err(e) = svc.period(now) {
            tracing::warn!("while stopping: {e:#}");
            break;
        }
        if svc.lp.volts() == [0.0; 2] && svc.lp.deadman.at_rest() {
            break; // standing still
        }
        next += period.as_nanos() as u64;
        let now = monotonic_ns();
        if next > now {
            std::thread::sleep(Duration::from_nanos(next - now));
        }
    }
    svc.boards.stop(monotonic_ns());
    svc.report(&rt);
    let _ = rt.publish_health();
    tracing::info!(
        speeds = ?svc.lp.odometry().wheel_speed, encoder = ?svc.lp.counters, link = ?svc.boards.counters(),
        "stopped"
    );
    result.context("actuator loop")
}

/// Puts this (single-threaded) process under SCHED_FIFO at `priority`; logs and carries on if the
/// system refuses (no CAP_SYS_NICE).
fn set_realtime(priority: u8) {
    match wheelchair_actuator::sched::fifo(priority) {
        Ok(()) => tracing::info!(priority, "SCHED_FIFO"),
        Err(e) => {
            tracing::warn!(priority, error = %e, "cannot use SCHED_FIFO; normal scheduling")
        }
    }
}

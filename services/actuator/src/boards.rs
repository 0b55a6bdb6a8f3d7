//! The boards behind one of the two backends ([`crate::Backend`]), driven the same way each
//! period: [`Boards::receive`] (the newest encoder counters), then [`Boards::send`] (the drive
//! voltages).

use crate::serial::{DeviceOpener, EncoderSample, Exchange, LinkCounters, SerialBoards};
use crate::sim_link::{read_time, Silence, SimLink};
use shared_types::{EncoderTicks, MotorDrive};
use wheelchair_runtime::{Publisher, Subscriber};

/// wheelchair-world's simulated boards: `MotorDrive` out, `EncoderTicks` in.
pub struct SimBoards {
    drive: Publisher<MotorDrive>,
    ticks: Subscriber<EncoderTicks>,
    link: SimLink,
}

impl SimBoards {
    /// The simulated boards on these ports.
    pub fn new(drive: Publisher<MotorDrive>, ticks: Subscriber<EncoderTicks>) -> Self {
        Self {
            drive,
            ticks,
            link: SimLink::default(),
        }
    }
}

/// The motor boards the loop drives.
pub enum Boards {
    /// wheelchair-world's simulated boards.
    Sim(Box<SimBoards>),
    /// The serial motor boards.
    Serial(Box<SerialBoards<DeviceOpener>>),
}

impl Boards {
    /// The newest encoder counters at `now_ns` and the link state; the simulated link judges its
    /// silence with `reply_timeout_ns` and `link_timeout_ns` ([`crate::sim_link`]).
    pub fn receive(
        &mut self,
        now_ns: u64,
        reply_timeout_ns: u64,
        link_timeout_ns: u64,
    ) -> anyhow::Result<Exchange> {
        match self {
            Boards::Serial(b) => Ok(b.receive(now_ns)),
            Boards::Sim(sim) => {
                let mut ex = Exchange::default();
                if let Some(t) = sim.ticks.latest()? {
                    ex.sample = Some(EncoderSample {
                        counters: t.counter,
                        received_ns: t.received_ns,
                        read_ns: read_time(t.header().stamp_ns, t.received_ns, now_ns),
                    });
                    ex.reconnected = sim.link.on_report(now_ns);
                } else if let Silence::WentDown(age) =
                    sim.link
                        .on_silence(now_ns, reply_timeout_ns, link_timeout_ns)
                {
                    tracing::warn!(
                        "no EncoderTicks from wheelchair-world for {} ms",
                        age / 1_000_000
                    );
                }
                ex.down = sim.link.is_down();
                Ok(ex)
            }
        }
    }

    /// Asks the serial boards for their counters without driving (the take-over window); the
    /// simulated boards publish them on their own.
    pub fn request_encoders(&mut self, now_ns: u64) {
        if let Boards::Serial(b) = self {
            b.request_encoders(now_ns);
        }
    }

    /// Sends the drive voltages; `brake` asks the simulated boards to hold the parking brakes
    /// (the serial boards brake on their own when stopped or when their watchdog trips).
    pub fn send(&mut self, volts: [f64; 2], brake: bool, now_ns: u64) -> anyhow::Result<()> {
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
    pub fn stop(&mut self, now_ns: u64) {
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

    /// The link's counters.
    pub fn counters(&self) -> LinkCounters {
        match self {
            Boards::Serial(b) => b.counters,
            Boards::Sim(sim) => sim.link.counters,
        }
    }

    /// True while the boards are unreachable.
    pub fn is_down(&self) -> bool {
        match self {
            Boards::Serial(b) => !b.is_up(),
            Boards::Sim(sim) => sim.link.is_down(),
        }
    }
}

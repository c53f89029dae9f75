//! Prometheus metrics (`/metrics`): tick lateness, rooms, clients, writer backlog, input
//! starvations and skips, silent and replaced connections.

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;
use std::sync::atomic::AtomicU64;

/// Every metric of the server process.
pub struct Metrics {
    registry: Registry,
    /// How late each tick ran after its deadline, s (all rooms).
    pub tick_lateness: Histogram,
    /// Ticks stepped or broadcast, all rooms.
    pub ticks: Counter,
    /// Rooms ticking now.
    pub rooms: Gauge,
    /// WebSocket clients connected now.
    pub clients: Gauge,
    /// Commands queued for the store writer and not yet committed.
    pub writer_backlog: Gauge,
    /// Tick rows committed.
    pub ticks_written: Counter,
    /// Store commands that could not be written (should stay 0).
    pub writer_lost: Counter,
    /// Time per writer transaction, s.
    pub writer_batch_seconds: Histogram,
    /// Ticks that found a seat's input queue empty (the last input repeated), all rooms.
    pub input_starved: Counter,
    /// Inputs dropped unapplied because a seat's queue ran past its bound, all rooms.
    pub input_skipped: Counter,
    /// Inputs that came after a repeat had played their tick (dropped), all rooms.
    pub input_late: Counter,
    /// Connections closed for silence (no pong or other frame within the deadline).
    pub silent_closed: Counter,
    /// Seats taken over by a newer connection from a stale one.
    pub seats_replaced: Counter,
    /// Client messages refused (malformed, unknown, rate limited, oversized, bad token).
    pub client_errors: Counter,
    /// CPU seconds used by this process (user + system), updated at each scrape.
    pub process_cpu_seconds: Gauge<f64, AtomicU64>,
    /// The database file and its WAL, bytes (sampled every 10 s).
    pub db_bytes: Gauge,
    /// Free bytes on the database's disk (sampled every 10 s).
    pub disk_free_bytes: Gauge,
    /// Growth of the database over the last hour, bytes per hour.
    pub db_growth_bytes_per_hour: Gauge<f64, AtomicU64>,
    /// 1 while the free disk is under `--min-free-disk`.
    pub disk_low: Gauge,
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    /// A fresh registry with every metric registered.
    pub fn new() -> Self {
        let mut registry = Registry::default();
        let lateness_buckets = [0.0001, 0.00025, 0.0005, 0.001, 0.0015, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.5];
        let m = Self {
            tick_lateness: Histogram::new(lateness_buckets),
            ticks: Counter::default(),
            rooms: Gauge::default(),
            clients: Gauge::default(),
            writer_backlog: Gauge::default(),
            ticks_written: Counter::default(),
            writer_lost: Counter::default(),
            writer_batch_seconds: Histogram::new([0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0]),
            client_errors: Counter::default(),
            input_starved: Counter::default(),
            input_skipped: Counter::default(),
            input_late: Counter::default(),
            silent_closed: Counter::default(),
            seats_replaced: Counter::default(),
            process_cpu_seconds: Gauge::default(),
            db_bytes: Gauge::default(),
            disk_free_bytes: Gauge::default(),
            db_growth_bytes_per_hour: Gauge::default(),
            disk_low: Gauge::default(),
            registry: Registry::default(),
        };
        registry.register("corral_tick_lateness_seconds", "Delay of each room tick after its deadline", m.tick_lateness.clone());
        registry.register("corral_ticks", "Room ticks run", m.ticks.clone());
        registry.register("corral_rooms", "Rooms ticking", m.rooms.clone());
        registry.register("corral_clients", "WebSocket clients connected", m.clients.clone());
        registry.register("corral_writer_backlog", "Store commands queued, not yet committed", m.writer_backlog.clone());
        registry.register("corral_tick_rows_written", "Tick rows committed to SQLite", m.ticks_written.clone());
        registry.register("corral_writer_lost", "Store commands that could not be written", m.writer_lost.clone());
        registry.register("corral_writer_batch_seconds", "Duration of each store transaction", m.writer_batch_seconds.clone());
        registry.register("corral_client_errors", "Client messages refused", m.client_errors.clone());
        registry.register(
            "corral_input_starved_ticks",
            "Ticks a seat's input queue was empty (last input repeated)",
            m.input_starved.clone(),
        );
        registry.register(
            "corral_input_skipped",
            "Inputs dropped because a seat's queue ran past its bound",
            m.input_skipped.clone(),
        );
        registry.register(
            "corral_input_late",
            "Inputs that came after a repeat of the one before had played their tick",
            m.input_late.clone(),
        );
        registry.register("corral_silent_connections_closed", "Connections closed for missing pongs", m.silent_closed.clone());
        registry.register("corral_seats_replaced", "Seats taken over from a stale connection", m.seats_replaced.clone());
        registry.register("corral_process_cpu_seconds", "CPU seconds used by the server process", m.process_cpu_seconds.clone());
        registry.register("corral_db_bytes", "The database file and its WAL, bytes", m.db_bytes.clone());
        registry.register("corral_disk_free_bytes", "Free bytes on the database's disk", m.disk_free_bytes.clone());
        registry.register(
            "corral_db_growth_bytes_per_hour",
            "Growth of the database over the last hour, bytes per hour",
            m.db_growth_bytes_per_hour.clone(),
        );
        registry.register("corral_disk_low", "1 while the free disk is under --min-free-disk", m.disk_low.clone());
        Self { registry, ..m }
    }

    /// The text exposition format.
    pub fn render(&self) -> String {
        if let Some(cpu) = process_cpu_seconds() {
            self.process_cpu_seconds.set(cpu);
        }
        let mut out = String::new();
        let _ = encode(&mut out, &self.registry);
        out
    }
}

/// User + system CPU seconds of this process (Linux `/proc/self/stat`; None elsewhere).
pub fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the `(comm)`; utime and stime are fields 14 and 15 (1-based).
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

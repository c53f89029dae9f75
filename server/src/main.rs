//! The `corral` binary. See `lib.rs` for the layout.

use clap::{Parser, Subcommand};
use corral_server::core::limits::Limits;
use std::path::PathBuf;
use std::time::Duration;

/// mimalloc, not glibc's malloc: a loaded server allocates on many threads (rooms, sockets,
/// the store writer), and glibc's arena locks cost a sixth of its CPU at 500 rooms
/// (`perf` during `scripts/load-run 500 60`; docs/scale.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "corral", version, about = "Online first-person herding experiments: server, simulator, tools")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the game server: HTTP, WebSockets, rooms, the SQLite log.
    Serve {
        /// Address to listen on (port 0 = any free port; the address is printed).
        #[arg(long, default_value = "127.0.0.1:8080")]
        addr: String,
        /// SQLite file (created and migrated if missing).
        #[arg(long, default_value = "./corral.db")]
        db: PathBuf,
        /// Grace window for a disconnected participant, s.
        #[arg(long, default_value_t = 30.0)]
        grace: f64,
        /// The built web client to serve at `/` (without an `index.html` there: the client
        /// embedded in the binary at build time).
        #[arg(long, default_value = "web-client/dist")]
        web: PathBuf,
        /// Do not open the AA+AA demo room.
        #[arg(long)]
        no_demo: bool,
        /// Take a backup of the database into this folder every --backup-every
        /// (`corral-YYYYMMDDTHHMMSSZ.db`, checked before it takes its name).
        #[arg(long)]
        backup_dir: Option<PathBuf>,
        /// How often: a number and s, m, h or d.
        #[arg(long, default_value = "6h", value_parser = corral_server::cli::backup::parse_every)]
        backup_every: Duration,
        /// Scheduled backups kept in --backup-dir (the oldest go first).
        #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=1000))]
        backup_keep: u32,
        /// Warn (in the log, on the admin page, `corral_disk_low` in /metrics) when the
        /// database's disk has less free space than this: a number and K, M, G or T.
        #[arg(long, default_value = "1G", value_parser = corral_server::cli::backup::parse_bytes)]
        min_free_disk: u64,
        /// Log the demo room's trials and ticks too (by default it logs its room row only:
        /// left running, it would write several MB an hour).
        #[arg(long)]
        log_demo: bool,
        /// Store writer batch interval, ms.
        #[arg(long, default_value_t = 250)]
        batch_ms: u64,
        /// A study deployment: only admins open rooms (no anonymous `POST /api/rooms`), and
        /// `/join` enters only studies an admin created (no bare `/join`, no demo study).
        #[arg(long)]
        closed_rooms: bool,
        /// The anonymous room API also takes condition files (`conditions_csv`): for a lab
        /// network, tests and load runs. By default: shipped condition files only.
        #[arg(long)]
        custom_rooms: bool,
        /// Where clients reach the server, e.g. `https://corral.example.org` (an `https://`
        /// URL marks the admin cookie `Secure`).
        #[arg(long)]
        public_url: Option<String>,
        /// Rooms running at once, all kinds.
        #[arg(long, default_value_t = Limits::default().max_rooms)]
        max_rooms: usize,
        /// Rooms open at once through the anonymous room API.
        #[arg(long, default_value_t = Limits::default().max_anonymous_rooms)]
        max_anonymous_rooms: usize,
        /// Anonymous rooms one address may open per minute.
        #[arg(long, default_value_t = Limits::default().rooms_per_minute)]
        rooms_per_minute: u32,
        /// `/join` arrivals one address may make per minute.
        #[arg(long, default_value_t = Limits::default().joins_per_minute)]
        joins_per_minute: u32,
        /// Connections one spectator token may hold at once.
        #[arg(long, default_value_t = Limits::default().spectators_per_token)]
        spectators_per_token: u32,
        /// Viewers of the public demo view at once.
        #[arg(long, default_value_t = Limits::default().demo_viewers)]
        demo_viewers: u32,
        /// A lobby nobody joins (or an anonymous room nobody watches) ends after this long, s.
        #[arg(long, default_value_t = Limits::default().room_idle_s)]
        room_idle: f64,
        /// A client must send a request's headers within this long, s.
        #[arg(long, default_value_t = Limits::default().header_read_timeout_s)]
        header_timeout: f64,
        /// At shutdown, connections get this long to finish before they are cut, s.
        #[arg(long, default_value_t = Limits::default().shutdown_deadline_s)]
        shutdown_deadline: f64,
        /// A consented participant unseen this long frees their place in a slot, s.
        #[arg(long, default_value_t = Limits::default().participant_timeout_s)]
        participant_timeout: f64,
        /// Open connections (HTTP and WebSocket) from one address.
        #[arg(long, default_value_t = Limits::default().connections_per_address)]
        connections_per_address: usize,
        /// A WebSocket silent this long (no pong, no input) is closed and its seat released, s.
        #[arg(long, default_value_t = Limits::default().pong_timeout_s)]
        pong_timeout: f64,
        /// A seat's connection silent this long may be taken over by a newer one, s.
        #[arg(long, default_value_t = Limits::default().stale_after_s)]
        stale_after: f64,
    },
    /// Run trials headless with artificial herders in every slot; JSON lines on stdout.
    Simulate(corral_server::cli::simulate::SimulateArgs),
    /// Write fresh random condition rows in the original file format (robustness runs).
    Conditions(corral_server::cli::simulate::RandomConditionsArgs),
    /// Headless participants over real WebSockets, for tests and load runs.
    Bot(corral_server::cli::bot::BotArgs),
    /// A TCP proxy that adds one-way delay, in-order jitter and stalls (netcode tests).
    Netem(corral_server::cli::netem::NetemArgs),
    /// Write the log as files: ticks (tidy, unity or jsonl), trials, events, participants, codebook.
    Export(corral_server::cli::export::ExportArgs),
    /// Read recordings in the original Unity layout into the database.
    Import(corral_server::cli::import::ImportArgs),
    /// A consistent copy of the database while the server runs (checked, then renamed into place).
    Backup(corral_server::cli::backup::BackupArgs),
    /// Delete what no study owns: the demo room's logged trials or the anonymous API's rooms.
    Prune(corral_server::cli::prune::PruneArgs),
    /// Manage lab admin accounts.
    Admin {
        #[command(subcommand)]
        command: AdminCommand,
    },
}

#[derive(Subcommand)]
enum AdminCommand {
    /// Create an admin (or set a new password); the password comes from a prompt or stdin.
    CreateUser {
        /// Login name.
        name: String,
        /// SQLite file.
        #[arg(long, default_value = "./corral.db")]
        db: PathBuf,
    },
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => corral_server::cli::simulate::run(args),
        Command::Conditions(args) => corral_server::cli::simulate::random_conditions(args),
        Command::Serve {
            addr,
            db,
            grace,
            web,
            no_demo,
            log_demo,
            backup_dir,
            backup_every,
            backup_keep,
            min_free_disk,
            batch_ms,
            closed_rooms,
            custom_rooms,
            public_url,
            max_rooms,
            max_anonymous_rooms,
            rooms_per_minute,
            joins_per_minute,
            spectators_per_token,
            demo_viewers,
            room_idle,
            header_timeout,
            shutdown_deadline,
            participant_timeout,
            connections_per_address,
            pong_timeout,
            stale_after,
        } => runtime().and_then(|rt| {
            rt.block_on(async {
                tracing_subscriber::fmt()
                    .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
                    .with_writer(std::io::stderr)
                    .init();
                let listener = tokio::net::TcpListener::bind(&addr).await.map_err(|e| anyhow::anyhow!("cannot listen on {addr}: {e}"))?;
                let local = listener.local_addr()?;
                println!("corral serving on http://{local}  (demo room: http://{local}/demo)");
                let config = corral_server::http::state::ServeConfig {
                    db,
                    grace_s: grace,
                    web_dir: Some(web),
                    embedded_web: true,
                    demo_room: !no_demo,
                    log_demo,
                    backup: backup_dir.map(|dir| corral_server::http::state::BackupSchedule { dir, every: backup_every, keep: backup_keep as usize }),
                    min_free_disk_bytes: min_free_disk,
                    batch_interval: Duration::from_millis(batch_ms.max(1)),
                    open_rooms: !closed_rooms,
                    // A study deployment has no demo study: a bare /join is refused.
                    demo_study: !closed_rooms,
                    custom_rooms,
                    public_url,
                    limits: Limits {
                        max_rooms,
                        max_anonymous_rooms,
                        rooms_per_minute,
                        joins_per_minute,
                        spectators_per_token,
                        demo_viewers,
                        room_idle_s: room_idle,
                        header_read_timeout_s: header_timeout,
                        shutdown_deadline_s: shutdown_deadline,
                        participant_timeout_s: participant_timeout,
                        connections_per_address,
                        pong_timeout_s: pong_timeout,
                        stale_after_s: stale_after,
                        ..Limits::default()
                    },
                    ..Default::default()
                };
                let shutdown = async {
                    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
                    tokio::select! {
                        _ = tokio::signal::ctrl_c() => {}
                        _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {}
                    }
                    eprintln!("shutting down: interrupting open trials, finishing writes…");
                };
                corral_server::cli::serve::serve(listener, config, shutdown).await
            })
        }),
        Command::Bot(args) => runtime().and_then(|rt| rt.block_on(corral_server::cli::bot::run(args))),
        Command::Netem(args) => runtime().and_then(|rt| rt.block_on(corral_server::cli::netem::run(args))),
        Command::Export(args) => runtime().and_then(|rt| rt.block_on(corral_server::cli::export::run(args))),
        Command::Import(args) => runtime().and_then(|rt| rt.block_on(corral_server::cli::import::run(args))),
        Command::Backup(args) => runtime().and_then(|rt| rt.block_on(corral_server::cli::backup::run(args))),
        Command::Prune(args) => runtime().and_then(|rt| rt.block_on(corral_server::cli::prune::run(args))),
        Command::Admin { command: AdminCommand::CreateUser { name, db } } => runtime().and_then(|rt| {
            rt.block_on(async {
                let password = corral_server::cli::admin::read_password()?;
                let pool = corral_server::db::store::open(&db).await?;
                let created = corral_server::cli::admin::create_user(&pool, &name, &password).await?;
                println!("{} admin `{name}` in {}", if created { "created" } else { "new password for" }, db.display());
                Ok(())
            })
        }),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread().enable_all().build()?)
}

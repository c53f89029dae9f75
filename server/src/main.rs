//! The `corral` binary. See `lib.rs` for the layout.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::time::Duration;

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
        /// The built web client to serve at `/`.
        #[arg(long, default_value = "web-client/dist")]
        web: PathBuf,
        /// Do not open the AA+AA demo room.
        #[arg(long)]
        no_demo: bool,
        /// Store writer batch interval, ms.
        #[arg(long, default_value_t = 250)]
        batch_ms: u64,
        /// Only admins may open rooms (a study deployment); by default anyone may (demos, bots).
        #[arg(long)]
        closed_rooms: bool,
    },
    /// Run trials headless with artificial herders in every slot; JSON lines on stdout.
    Simulate(corral_server::simulate::SimulateArgs),
    /// Headless participants over real WebSockets, for tests and load runs.
    Bot(corral_server::bot::BotArgs),
    /// Write the log as files: ticks (tidy, unity or jsonl), trials, events, participants, codebook.
    Export(corral_server::export::ExportArgs),
    /// Read recordings in the original Unity layout into the database.
    Import(corral_server::import::ImportArgs),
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
        Command::Simulate(args) => corral_server::simulate::run(args),
        Command::Serve { addr, db, grace, web, no_demo, batch_ms, closed_rooms } => runtime().and_then(|rt| {
            rt.block_on(async {
                tracing_subscriber::fmt()
                    .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
                    .with_writer(std::io::stderr)
                    .init();
                let listener = tokio::net::TcpListener::bind(&addr).await.map_err(|e| anyhow::anyhow!("cannot listen on {addr}: {e}"))?;
                let local = listener.local_addr()?;
                println!("corral serving on http://{local}  (demo room: http://{local}/demo)");
                let config = corral_server::app::ServeConfig {
                    db,
                    grace_s: grace,
                    web_dir: Some(web),
                    demo_room: !no_demo,
                    batch_interval: Duration::from_millis(batch_ms.max(1)),
                    open_rooms: !closed_rooms,
                    demo_study: true,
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
                corral_server::app::serve(listener, config, shutdown).await
            })
        }),
        Command::Bot(args) => runtime().and_then(|rt| rt.block_on(corral_server::bot::run(args))),
        Command::Export(args) => runtime().and_then(|rt| rt.block_on(corral_server::export::run(args))),
        Command::Import(args) => runtime().and_then(|rt| rt.block_on(corral_server::import::run(args))),
        Command::Admin { command: AdminCommand::CreateUser { name, db } } => runtime().and_then(|rt| {
            rt.block_on(async {
                let password = corral_server::admin::read_password()?;
                let pool = corral_server::store::open(&db).await?;
                let created = corral_server::admin::create_user(&pool, &name, &password).await?;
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

//! `corral serve`, the composition root: opens the store, starts the writer, the clock
//! and the room runtime, builds the app state and the routes, accepts connections, and
//! shuts down gracefully (trials interrupted and logged, the writer flushed).

use crate::core::metrics::Metrics;
use crate::db::store;
use crate::http::state::{App, ServeConfig};
use crate::runtime::room::RoomEnv;
use anyhow::Context;
use std::collections::HashMap;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio::task::JoinSet;

/// The rooms' runtime; shut down without blocking however `serve` ends (a runtime may
/// not be dropped normally inside another one).
struct RoomRuntime(Option<tokio::runtime::Runtime>);

impl RoomRuntime {
    fn handle(&self) -> tokio::runtime::Handle {
        self.0.as_ref().expect("room runtime").handle().clone()
    }
}

impl Drop for RoomRuntime {
    fn drop(&mut self) {
        if let Some(rt) = self.0.take() {
            rt.shutdown_background();
        }
    }
}

/// Accepts connections until `shutdown` resolves, then stops the rooms (`stop`), asks
/// every connection to finish, and cuts what is left after the shutdown deadline.
///
/// Every connection is HTTP/1 with a header-read timeout: a client that opens a socket
/// and sends nothing, or half a request, is closed after `header_read_timeout_s`
/// (idle keep-alive connections too). Upgraded WebSockets leave this loop; they close
/// themselves when the rooms stop.
async fn accept_loop(
    listener: TcpListener,
    router: axum::Router,
    limits: &crate::core::limits::Limits,
    stop: watch::Sender<bool>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let header_timeout = Duration::from_secs_f64(limits.header_read_timeout_s.max(0.1));
    let deadline = Duration::from_secs_f64(limits.shutdown_deadline_s.max(0.0));
    let (bye_tx, bye_rx) = watch::channel(false);
    let mut conns = JoinSet::new();
    let per_address: crate::core::limits::ConnCounts = Default::default();
    tokio::pin!(shutdown);
    loop {
        let (tcp, addr) = tokio::select! {
            r = listener.accept() => match r {
                Ok(c) => c,
                Err(e) => {
                    // Out of file descriptors and the like: wait a moment, go on.
                    tracing::warn!("accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
            Some(_) = conns.join_next(), if !conns.is_empty() => continue,
        };
        // Snapshots are small and latency-bound: no Nagle delay on any connection.
        let _ = tcp.set_nodelay(true);
        let peer = crate::core::limits::Peer(addr);
        // At most so many connections from one address (a WebSocket keeps its count
        // for as long as it lives); more are closed at once.
        let Some(slot) = crate::core::limits::ConnSlot::take(&per_address, peer.key(), limits.connections_per_address) else {
            drop(tcp);
            continue;
        };
        let slot = Arc::new(slot);
        let svc = tower::ServiceExt::map_request(router.clone(), move |mut req: axum::http::Request<hyper::body::Incoming>| {
            req.extensions_mut().insert(peer);
            req.extensions_mut().insert(slot.clone());
            req.map(axum::body::Body::new)
        });
        let svc = hyper_util::service::TowerToHyperService::new(svc);
        let mut bye = bye_rx.clone();
        conns.spawn(async move {
            let conn = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout)
                .serve_connection(TokioIo::new(tcp), svc)
                .with_upgrades();
            tokio::pin!(conn);
            tokio::select! {
                _ = conn.as_mut() => return,
                _ = bye.changed() => conn.as_mut().graceful_shutdown(),
            }
            let _ = conn.await;
        });
    }
    drop(listener);
    // Rooms interrupt their trials now, whatever the clients do; sockets close.
    let _ = stop.send(true);
    let _ = bye_tx.send(true);
    let n = conns.len();
    if tokio::time::timeout(deadline, async { while conns.join_next().await.is_some() {} }).await.is_err() {
        tracing::warn!("{} of {n} connection(s) still open after the {deadline:?} shutdown deadline: closed", conns.len());
        conns.abort_all();
        while conns.join_next().await.is_some() {}
    }
}

/// Runs the server on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    config: ServeConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let pool = store::open(&config.db).await.with_context(|| format!("cannot open database {}", config.db.display()))?;
    let interrupted = store::recover(&pool).await?;
    if !interrupted.is_empty() {
        tracing::warn!("marked {} trial(s) left running by an earlier crash as interrupted: {interrupted:?}", interrupted.len());
    }
    let metrics = Arc::new(Metrics::new());
    let (store, writer) = store::start_writer(pool.clone(), metrics.clone(), config.batch_interval);
    let (stop_tx, stop_rx) = watch::channel(false);
    let clock = crate::runtime::clock::Clock::start();
    let room_runtime = RoomRuntime(Some(
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("corral-room")
            .on_thread_start(crate::runtime::clock::raise_priority)
            .enable_time()
            .build()
            .context("cannot start the room runtime")?,
    ));
    let room_env = RoomEnv {
        store: store.clone(),
        metrics: metrics.clone(),
        trial_ids: store::IdAllocator::new(pool.clone(), store::IdTable::Trials, 1000).await?,
        shutdown: stop_rx.clone(),
        clock: clock.clone(),
        runtime: room_runtime.handle(),
    };
    let app = App::new(config.clone(), pool.clone(), room_env).await?;
    crate::http::admin::warm_up().await;
    let _ = tokio::task::spawn_blocking(crate::core::policies::preload_shipped).await;
    if config.demo_study {
        *app.demo_study.lock().unwrap() = Some(crate::db::studies::ensure_demo_study(&app.pool).await?);
    }
    if config.demo_room {
        let mut spec = crate::core::rooms::demo_spec(app.room_defaults());
        spec.unwatched_end_s = None;
        spec.log_trials = config.log_demo;
        let opened = app.open_room(spec).map_err(|f| anyhow::anyhow!("no room for the demo: limit {}", f.0))?;
        *app.demo_room.lock().unwrap() = Some(opened.room_id);
    }
    let router = crate::http::routes::router(app.clone());
    tracing::info!("listening on http://{}", listener.local_addr()?);
    // The janitor: finished rooms and their tokens are forgotten after a while.
    let janitor = {
        let app = app.clone();
        let mut stop = app.shutdown.clone();
        tokio::spawn(async move {
            let mut since = HashMap::new();
            let mut every = tokio::time::interval(Duration::from_secs(1));
            loop {
                tokio::select! {
                    _ = every.tick() => app.prune(&mut since),
                    _ = stop.changed() => return,
                }
            }
        })
    };
    // The disk: the database's size, its growth and the free space, every 10 s, into
    // /metrics and the admin page; a warning in the log when the free space runs low.
    let disk = {
        let app = app.clone();
        let mut stop = app.shutdown.clone();
        tokio::spawn(async move {
            let mut growth = crate::db::disk::Growth::default();
            let mut every = tokio::time::interval(Duration::from_secs(10));
            loop {
                tokio::select! {
                    _ = every.tick() => {}
                    _ = stop.changed() => return,
                }
                let db = app.config.db.clone();
                let Ok((bytes, free)) =
                    tokio::task::spawn_blocking(move || (crate::db::disk::db_bytes(&db), crate::db::disk::free_bytes(&db))).await
                else {
                    continue;
                };
                let rate = growth.sample(std::time::Instant::now(), bytes);
                let min = app.config.min_free_disk_bytes;
                let low = free.is_some_and(|f| f < min);
                let was_low = std::mem::replace(&mut app.disk.lock().unwrap().disk_low, low);
                if low && !was_low {
                    tracing::warn!(
                        "free disk is {} MiB, under --min-free-disk ({} MiB): the database ({} MiB) cannot grow for long; when the disk is full, rooms end `store_unavailable`",
                        free.unwrap_or(0) >> 20,
                        min >> 20,
                        bytes >> 20
                    );
                } else if was_low && !low {
                    tracing::info!("free disk is back over --min-free-disk: {} MiB", free.unwrap_or(0) >> 20);
                }
                {
                    let mut d = app.disk.lock().unwrap();
                    d.db_bytes = bytes;
                    d.disk_free_bytes = free;
                    d.db_growth_bytes_per_hour = rate;
                }
                let m = &app.metrics;
                m.db_bytes.set(bytes as i64);
                m.disk_free_bytes.set(free.map_or(-1, |f| f.min(i64::MAX as u64) as i64));
                m.db_growth_bytes_per_hour.set(rate.unwrap_or(0.0));
                m.disk_low.set(low as i64);
            }
        })
    };
    // Scheduled online backups: a checked copy every `every`, the oldest beyond `keep` removed.
    let backups = match config.backup.clone() {
        None => None,
        Some(plan) => {
            std::fs::create_dir_all(&plan.dir)
                .with_context(|| format!("cannot create the backup folder {}", plan.dir.display()))?;
            let db = config.db.clone();
            let mut stop = app.shutdown.clone();
            Some(tokio::spawn(async move {
                let mut every = tokio::time::interval_at(tokio::time::Instant::now() + plan.every, plan.every);
                every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                loop {
                    tokio::select! {
                        _ = every.tick() => {}
                        _ = stop.changed() => return,
                    }
                    let out = plan.dir.join(crate::db::backup::scheduled_name(time::OffsetDateTime::now_utc()));
                    match crate::db::backup::backup(&db, &out, |_, _| {}).await {
                        Ok(b) => tracing::info!(path = %b.path.display(), bytes = b.bytes, seconds = b.seconds, "backup taken"),
                        Err(e) => tracing::error!(path = %out.display(), "backup failed: {e}"),
                    }
                    match crate::db::backup::prune_scheduled(&plan.dir, plan.keep) {
                        Ok(gone) => gone.iter().for_each(|p| tracing::info!(path = %p.display(), "old backup removed")),
                        Err(e) => tracing::error!("cannot prune old backups: {e}"),
                    }
                }
            }))
        }
    };
    accept_loop(listener, router, &config.limits, stop_tx, shutdown).await;
    if let Some(b) = backups {
        b.abort();
    }
    janitor.abort();
    disk.abort();
    // Rooms interrupt their trials and log it; then everything queued is committed.
    let mut tasks = std::mem::take(&mut *app.room_tasks.lock().unwrap());
    let _ = tokio::time::timeout(Duration::from_secs(5), async { while tasks.join_next().await.is_some() {} }).await;
    store.flush().await;
    clock.stop();
    drop(room_runtime);
    drop(store);
    drop(app);
    let _ = tokio::time::timeout(Duration::from_secs(5), writer).await;
    // Closing the last connection checkpoints the WAL into the file and removes it: what
    // is left on disk is the database alone.
    let _ = tokio::time::timeout(Duration::from_secs(5), pool.close()).await;
    Ok(())
}

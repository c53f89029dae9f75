//! `corral netem`: a TCP proxy that makes a link look like the internet, for tests, load
//! runs and the browser: every chunk read in either direction is written on after a
//! one-way delay plus gaussian jitter, never reordered (as TCP delivers: a late chunk
//! holds back everything behind it), and with a small probability held longer (a stall:
//! a Wi-Fi hiccup or a retransmission). Round trip = twice `delay_ms`.

use clap::Args;
use rand::{Rng, SeedableRng};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// What the link does to each chunk, per direction.
#[derive(Args, Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Conditions {
    /// One-way delay, ms (the round trip is twice this).
    #[arg(long, default_value_t = 0.0)]
    pub delay_ms: f64,
    /// Standard deviation of the one-way delay, ms (gaussian; in order).
    #[arg(long, default_value_t = 0.0)]
    pub jitter_ms: f64,
    /// Probability that a chunk is held `stall_ms` longer (everything behind it waits).
    #[arg(long, default_value_t = 0.0)]
    pub stall_prob: f64,
    /// Length of a stall, ms.
    #[arg(long, default_value_t = 200.0)]
    pub stall_ms: f64,
}

impl Default for Conditions {
    fn default() -> Self {
        Self { delay_ms: 0.0, jitter_ms: 0.0, stall_prob: 0.0, stall_ms: 200.0 }
    }
}

impl Conditions {
    /// Whether the link is left as it is.
    pub fn is_clean(&self) -> bool {
        self.delay_ms <= 0.0 && self.jitter_ms <= 0.0 && self.stall_prob <= 0.0
    }
}

/// Arguments of `corral netem`.
#[derive(Args, Debug, Clone)]
pub struct NetemArgs {
    /// Address to listen on (port 0 = any; the address is printed).
    #[arg(long, default_value = "127.0.0.1:9080")]
    pub listen: String,
    /// The server to forward to, e.g. 127.0.0.1:8080.
    #[arg(long)]
    pub upstream: String,
    /// The link.
    #[command(flatten)]
    pub conditions: Conditions,
    /// Seed of the jitter and stalls.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs `corral netem` until Ctrl-C.
pub async fn run(args: NetemArgs) -> anyhow::Result<()> {
    let listener = TcpListener::bind(&args.listen).await?;
    let upstream: SocketAddr = tokio::net::lookup_host(&args.upstream)
        .await?
        .next()
        .ok_or_else(|| anyhow::anyhow!("cannot resolve {}", args.upstream))?;
    println!("corral netem on {} -> {upstream}: {:?}", listener.local_addr()?, args.conditions);
    tokio::select! {
        _ = serve(listener, upstream, args.conditions, args.seed) => {}
        _ = tokio::signal::ctrl_c() => {}
    }
    Ok(())
}

/// Starts a proxy on `listen` (e.g. `127.0.0.1:0`) in front of `upstream`; returns its
/// address. It runs until the runtime ends.
pub async fn spawn(listen: &str, upstream: SocketAddr, conditions: Conditions, seed: u64) -> std::io::Result<SocketAddr> {
    let listener = TcpListener::bind(listen).await?;
    let addr = listener.local_addr()?;
    tokio::spawn(serve(listener, upstream, conditions, seed));
    Ok(addr)
}

async fn serve(listener: TcpListener, upstream: SocketAddr, conditions: Conditions, seed: u64) {
    let mut n = 0u64;
    loop {
        let Ok((client, _)) = listener.accept().await else {
            tokio::time::sleep(Duration::from_millis(50)).await;
            continue;
        };
        n += 1;
        let seed = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15).wrapping_add(n);
        tokio::spawn(async move {
            let Ok(server) = TcpStream::connect(upstream).await else { return };
            let _ = client.set_nodelay(true);
            let _ = server.set_nodelay(true);
            let (cr, cw) = client.into_split();
            let (sr, sw) = server.into_split();
            let up = tokio::spawn(pump(cr, sw, conditions, seed));
            let down = tokio::spawn(pump(sr, cw, conditions, seed ^ 0x5555));
            let _ = tokio::join!(up, down);
        });
    }
}

/// One direction: read chunks, stamp each with its release time, write them in order.
async fn pump(mut from: tokio::net::tcp::OwnedReadHalf, mut to: tokio::net::tcp::OwnedWriteHalf, c: Conditions, seed: u64) {
    let (tx, mut rx) = mpsc::channel::<(Instant, Vec<u8>)>(4096);
    let reader = tokio::spawn(async move {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut last = Instant::now();
        let mut buf = vec![0u8; 64 * 1024];
        loop {
            let n = match from.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            let at = release(Instant::now(), &mut last, &c, &mut rng);
            if tx.send((at, buf[..n].to_vec())).await.is_err() {
                break;
            }
        }
    });
    while let Some((at, bytes)) = rx.recv().await {
        tokio::time::sleep_until(at).await;
        if to.write_all(&bytes).await.is_err() {
            break;
        }
    }
    let _ = to.shutdown().await;
    reader.abort();
}

/// When a chunk read at `now` is written on: never before the chunk before it.
fn release(now: Instant, last: &mut Instant, c: &Conditions, rng: &mut impl Rng) -> Instant {
    let mut ms = c.delay_ms + c.jitter_ms * gaussian(rng);
    ms = ms.max(0.0);
    if c.stall_prob > 0.0 && rng.random::<f64>() < c.stall_prob {
        ms += c.stall_ms;
    }
    let at = (now + Duration::from_secs_f64(ms / 1e3)).max(*last);
    *last = at;
    at
}

fn gaussian(rng: &mut impl Rng) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random::<f64>();
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn delays_in_order_and_stalls() {
        // An echo server behind the proxy: each chunk comes back after two one-way delays.
        let echo = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let echo_addr = echo.local_addr().unwrap();
        tokio::spawn(async move {
            while let Ok((mut s, _)) = echo.accept().await {
                tokio::spawn(async move {
                    let mut b = [0u8; 1024];
                    while let Ok(n) = s.read(&mut b).await {
                        if n == 0 || s.write_all(&b[..n]).await.is_err() {
                            break;
                        }
                    }
                });
            }
        });
        let c = Conditions { delay_ms: 30.0, jitter_ms: 5.0, stall_prob: 0.0, stall_ms: 0.0 };
        let proxy = spawn("127.0.0.1:0", echo_addr, c, 7).await.unwrap();
        let mut s = TcpStream::connect(proxy).await.unwrap();
        s.set_nodelay(true).unwrap();
        let mut rtts = Vec::new();
        let mut b = [0u8; 1];
        for i in 0..20u8 {
            let t = std::time::Instant::now();
            s.write_all(&[i]).await.unwrap();
            s.read_exact(&mut b).await.unwrap();
            assert_eq!(b[0], i, "in order");
            rtts.push(t.elapsed().as_secs_f64() * 1e3);
        }
        rtts.sort_by(f64::total_cmp);
        let median = rtts[10];
        assert!((45.0..150.0).contains(&median), "round trip about 60 ms: {rtts:?}");
        // Stalls: with probability 1 every chunk is held 100 ms more.
        let c = Conditions { delay_ms: 0.0, jitter_ms: 0.0, stall_prob: 1.0, stall_ms: 100.0 };
        let proxy = spawn("127.0.0.1:0", echo_addr, c, 7).await.unwrap();
        let mut s = TcpStream::connect(proxy).await.unwrap();
        let t = std::time::Instant::now();
        s.write_all(&[1]).await.unwrap();
        s.read_exact(&mut b).await.unwrap();
        assert!(t.elapsed() >= Duration::from_millis(195), "{:?}", t.elapsed());
    }

    #[test]
    fn release_times_never_go_backwards() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let c = Conditions { delay_ms: 10.0, jitter_ms: 20.0, stall_prob: 0.1, stall_ms: 50.0 };
        let t0 = Instant::now();
        let mut last = t0;
        let mut prev = t0;
        for i in 0..1000 {
            let at = release(t0 + Duration::from_micros(i * 100), &mut last, &c, &mut rng);
            assert!(at >= prev);
            prev = at;
        }
    }
}

//! The HTTP and WebSocket server (axum on a single-threaded tokio runtime):
//! the pages and their assets, the state WebSocket, the touch input it
//! carries, and the e-stop endpoints.
//!
//! | route | what |
//! | --- | --- |
//! | `GET /` | the console |
//! | `GET /touch` | the touch page |
//! | `GET /assets/NAME` | the pages' scripts and style |
//! | `GET /ws` | WebSocket: state documents to the page (text, JSON, ≤ 30 Hz, latest only); TUIO 1.1 OSC packets from it (binary), each forwarded unchanged as one UDP datagram to the mapper |
//! | `GET /api/state` | the newest state document |
//! | `GET /api/meta` | the robot's joint names and limits, the TUIO target |
//! | `POST /api/estop` | latch the emergency stop, as `dexctl stop` does |
//! | `POST /api/estop/clear` | clear it, as `dexctl stop --clear` does, only with the body `{"confirm": true}` (the console asks first) |
//!
//! Every request passes [`guard`] first (token, origin).

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use shm_layout::monotonic_ns;
use tokio::net::UdpSocket;
use tokio::sync::watch;

use super::access::{self, Offered};
use super::assets;
use super::state::ServerFigures;

/// The largest message a page may send (a TUIO bundle of 32 cursors is
/// about 1.6 kB).
pub const MAX_INPUT_BYTES: usize = 8192;
/// What the WebSocket may hold unsent beyond the socket's own buffer: one
/// state document and a little.
const MAX_WRITE_BUFFER: usize = 4 << 20;
/// The kernel's send buffer of each connection, bytes (Linux doubles it for
/// its bookkeeping): a few state documents (~14 kB each). Left to
/// autotuning it grows to megabytes for a page that stopped reading, which
/// then holds seconds of old documents before it misses any; this small
/// one keeps what a slow page is sent within a fraction of a second of the
/// newest, and still carries 1 MB/s at 100 ms of round trip.
pub const SEND_BUFFER: usize = 64 * 1024;

/// What every handler shares.
#[derive(Debug, Clone)]
pub struct App {
    pub prefix: String,
    /// The access token every request must carry.
    pub token: String,
    /// The address the server is bound to.
    pub bind: SocketAddr,
    /// Where touch input goes (the mapper's TUIO address).
    pub tuio: SocketAddr,
    /// The newest state document and its sequence number.
    pub state: watch::Receiver<(u64, Arc<str>)>,
    pub figures: Arc<ServerFigures>,
    /// The socket TUIO datagrams leave from.
    pub udp: Arc<UdpSocket>,
    /// `/api/meta`, made once.
    pub meta: Arc<Value>,
    /// How long one document may wait to be sent before the connection
    /// is closed (`--stall-timeout-s`).
    pub stall_timeout: Duration,
    /// The e-stop latch, its ports open since the server started (`None`:
    /// they could not be opened then; a press opens them).
    pub latch: Option<Arc<crate::launch::latch::LatchService>>,
}

/// The router of `app`.
pub fn router(app: App) -> Router {
    Router::new()
        .route("/", get(|| async { page(assets::CONSOLE_HTML) }))
        .route("/touch", get(|| async { page(assets::TOUCH_HTML) }))
        .route("/assets/{name}", get(asset))
        .route("/ws", get(ws))
        .route("/api/state", get(api_state))
        .route("/api/meta", get(api_meta))
        .route("/api/estop", post(|s| estop(s, false)))
        .route("/api/estop/clear", post(estop_clear))
        .layer(middleware::from_fn_with_state(app.clone(), guard))
        .with_state(app)
}

fn page(html: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        html,
    )
        .into_response()
}

async fn asset(axum::extract::Path(name): axum::extract::Path<String>) -> Response {
    match assets::asset(&name) {
        Some((mime, body)) => ([(header::CONTENT_TYPE, mime)], body).into_response(),
        None => (StatusCode::NOT_FOUND, format!("no asset {name:?}\n")).into_response(),
    }
}

fn header_str(h: &HeaderMap, name: header::HeaderName) -> Option<&str> {
    h.get(name).and_then(|v| v.to_str().ok())
}

/// Refuses a request without the token (401) or from another site's page
/// (403). A page opened with a valid `?token=` gets it as a cookie for its
/// later requests.
async fn guard(State(app): State<App>, req: Request, next: Next) -> Response {
    let h = req.headers();
    let query = req
        .uri()
        .query()
        .and_then(|q| access::query_param(q, "token"));
    let cookie_name = access::cookie_name(app.bind.port());
    let offered = Offered {
        query,
        authorization: header_str(h, header::AUTHORIZATION),
        cookie: header_str(h, header::COOKIE),
        cookie_name: &cookie_name,
    };
    let host = header_str(h, header::HOST);
    if !access::allowed(&app.token, offered) {
        return (
            StatusCode::UNAUTHORIZED,
            "this server needs its access token: open the address dexctl printed (…/?token=TOKEN), or send `Authorization: Bearer TOKEN`\n",
        )
            .into_response();
    }
    if !access::same_origin(header_str(h, header::ORIGIN), host) {
        return (
            StatusCode::FORBIDDEN,
            "refused: the request comes from a page of another origin\n",
        )
            .into_response();
    }
    let set_cookie = query.map(|_| {
        format!(
            "{cookie_name}={}; Path=/; HttpOnly; SameSite=Strict",
            app.token
        )
    });
    let mut resp = next.run(req).await;
    if let Some(c) = set_cookie.and_then(|c| HeaderValue::from_str(&c).ok()) {
        resp.headers_mut().insert(header::SET_COOKIE, c);
    }
    resp
}

async fn api_state(State(app): State<App>) -> Response {
    let doc = app.state.borrow().1.clone();
    (
        [(header::CONTENT_TYPE, "application/json")],
        doc.to_string(),
    )
        .into_response()
}

async fn api_meta(State(app): State<App>) -> Response {
    axum::Json(app.meta.as_ref().clone()).into_response()
}

/// What a clear must say to be carried out: the body `{"confirm": true}`
/// (the console sends it once its dialog was confirmed), so nothing clears
/// an operator's stop by one stray request; `Err` says what was wrong.
pub fn clear_confirmed(body: &[u8]) -> Result<(), String> {
    const HOW: &str =
        "send the body {\"confirm\": true} (the console asks for that confirmation first)";
    if body.iter().all(u8::is_ascii_whitespace) {
        return Err(format!(
            "refused: a clear of the emergency stop must be confirmed: {HOW}"
        ));
    }
    let v: Value = serde_json::from_slice(body)
        .map_err(|e| format!("refused: the clear's body is not JSON ({e}): {HOW}"))?;
    match v.get("confirm") {
        Some(Value::Bool(true)) => Ok(()),
        other => Err(format!(
            "refused: the clear's body has confirm = {}, not true: {HOW}",
            other.map_or("(missing)".to_string(), Value::to_string)
        )),
    }
}

/// `POST /api/estop/clear`: clears only a confirmed request (400 with the
/// reason otherwise; the latch stays).
async fn estop_clear(State(app): State<App>, body: axum::body::Bytes) -> Response {
    if let Err(why) = clear_confirmed(&body) {
        return (
            StatusCode::BAD_REQUEST,
            axum::Json(json!({ "ok": false, "error": why })),
        )
            .into_response();
    }
    estop(State(app), true).await
}

/// Latches or clears the stop through the latch the server keeps open
/// (publish, persist, wait for the devices to confirm), or, without one,
/// through `dexctl stop`'s own code (which opens the ports, and signals
/// when shared memory is unusable).
async fn estop(State(app): State<App>, clear: bool) -> Response {
    let prefix = app.prefix.clone();
    let latch = app.latch.as_ref().map(|l| l.handle());
    let done = tokio::task::spawn_blocking(move || match latch {
        Some(l) => l.change(clear, "dexctl web"),
        None => crate::launch::stop::change(&prefix, clear, "dexctl web"),
    })
    .await;
    match done {
        Ok(Ok(message)) => axum::Json(json!({ "ok": true, "message": message })).into_response(),
        Ok(Err(e)) => (
            StatusCode::INTERNAL_SERVER_ERROR,
            axum::Json(json!({ "ok": false, "error": format!("{e:#}") })),
        )
            .into_response(),
        Err(e) => (
            StatusCode::INTERNAL_SERVER_ERROR,
            axum::Json(json!({ "ok": false, "error": format!("e-stop task failed: {e}") })),
        )
            .into_response(),
    }
}

async fn ws(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    upgrade: WebSocketUpgrade,
) -> Response {
    upgrade
        .max_message_size(MAX_INPUT_BYTES)
        .max_write_buffer_size(MAX_WRITE_BUFFER)
        .on_upgrade(move |socket| client(app, peer, socket))
}

/// One page: a task sends it the newest document whenever there is a newer
/// one than it took (documents replaced meanwhile are missed, counted in
/// its [`super::state::ClientFigures`]; a send that blocks on a client that
/// stopped reading holds only that task and one document, and for at most
/// `app.stall_timeout`: then the connection is closed and counted as
/// stalled), while this task forwards its touch input.
async fn client(app: App, peer: SocketAddr, socket: WebSocket) {
    let figures = app.figures.clone();
    let mut rx = app.state.clone();
    let me = figures.join(peer.to_string(), rx.borrow().0);
    let (mut sink, mut stream) = socket.split();
    let (out_figures, out_me) = (figures.clone(), me.clone());
    let stall = app.stall_timeout;
    let mut sender = tokio::spawn(async move {
        loop {
            let (seq, doc) = rx.borrow_and_update().clone();
            let last = out_me.last_taken.load(Ordering::Relaxed);
            if seq > last {
                out_me.last_taken.store(seq, Ordering::Relaxed);
                out_me.skipped.fetch_add(seq - last - 1, Ordering::Relaxed);
                out_me
                    .sending_since_ns
                    .store(monotonic_ns().max(1), Ordering::Relaxed);
                let send = sink.send(Message::Text(doc.as_ref().into()));
                let sent = tokio::time::timeout(stall, send).await;
                out_me.sending_since_ns.store(0, Ordering::Relaxed);
                match sent {
                    Ok(Ok(())) => {}
                    Ok(Err(_)) => break,
                    Err(_) => {
                        out_figures.stalled.fetch_add(1, Ordering::Relaxed);
                        eprintln!(
                            "dexctl web: closed the connection of {peer}: a document waited {:.1} s to be sent (the page stopped reading; --stall-timeout-s)",
                            stall.as_secs_f64()
                        );
                        break;
                    }
                }
                out_me.sent.fetch_add(1, Ordering::Relaxed);
                out_figures.sent.fetch_add(1, Ordering::Relaxed);
            }
            if rx.changed().await.is_err() {
                break;
            }
        }
    });
    let reader = async {
        while let Some(Ok(msg)) = stream.next().await {
            match msg {
                Message::Binary(packet) => forward(&app, &packet).await,
                Message::Close(_) => break,
                _ => {}
            }
        }
    };
    // Either side ends the connection: the page closed it, or the sender
    // gave up on a page that stopped reading (its half of the socket is
    // dropped with the task, this one on return).
    tokio::select! {
        () = reader => {}
        _ = &mut sender => {}
    }
    sender.abort();
    figures.leave(&me, app.state.borrow().0);
}

/// Sends one packet from the page to the mapper, unchanged, if it is OSC.
async fn forward(app: &App, packet: &[u8]) {
    let osc = rosc::decoder::decode_udp(packet).is_ok_and(|(rest, _)| rest.is_empty());
    let sent = osc && app.udp.send_to(packet, app.tuio).await.is_ok();
    let counter = if sent {
        &app.figures.tuio_forwarded
    } else {
        &app.figures.tuio_refused
    };
    counter.fetch_add(1, Ordering::Relaxed);
}

#[cfg(test)]
mod tests {
    use super::clear_confirmed;

    #[test]
    fn a_clear_needs_the_body_confirm_true() {
        assert_eq!(clear_confirmed(br#"{"confirm": true}"#), Ok(()));
        assert_eq!(
            clear_confirmed(br#" {"confirm":true, "by": "console"} "#),
            Ok(())
        );
        for (body, says) in [
            (&b""[..], "must be confirmed"),
            (b"  \n", "must be confirmed"),
            (b"yes", "not JSON"),
            (br#"{"confirm": false}"#, "confirm = false"),
            (br#"{"confirm": "true"}"#, "confirm = \"true\""),
            (br#"{}"#, "confirm = (missing)"),
            (br#"[true]"#, "confirm = (missing)"),
        ] {
            let e = clear_confirmed(body).unwrap_err();
            assert!(e.contains(says), "{body:?}: {e}");
            assert!(e.contains(r#"{"confirm": true}"#), "{body:?}: {e}");
        }
    }
}

//! tonic's own refusals of a request, answered with the codes the gRPC spec and our
//! protos promise, for every service of a server at once:
//!
//! * **too large**: tonic refuses a request message over a service's
//!   `max_decoding_message_size` before any handler runs, with a trailers-only response
//!   carrying `grpc-status: 11` (OUT_OF_RANGE) and the message "Error, decoded message
//!   length too large: found N bytes, the limit is: M bytes"; a response message over
//!   `max_encoding_message_size` ends its stream with the same code in the trailers
//!   ("Error, encoded message length too large: ..."). Both become `grpc-status: 8`
//!   (RESOURCE_EXHAUSTED) with a sentence that names the method, the sizes and the
//!   setting that raises the limit.
//! * **undecodable**: a request that is not a valid protobuf encoding of the method's
//!   message (truncated, wrong wire types, a `string` field that is not UTF-8) is
//!   refused by tonic's prost codec with `grpc-status: 13` (INTERNAL, "failed to decode
//!   Protobuf message: ..."), which reads as a server fault. It is the caller's: it
//!   becomes `grpc-status: 3` (INVALID_ARGUMENT) naming the method and prost's reason
//!   (which names the field). The codec is shared by our clients, so the rewrite is
//!   here, on the server side only, where a decode error can only be a request's.
//!
//! Every other status passes untouched, and data frames are passed on as they come.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use http::HeaderValue;
use tonic::Code;
use tower_layer::Layer;
use tower_service::Service;

/// The start of tonic's message for a request over the decoding limit.
const TONIC_REQUEST_TOO_LARGE: &str = "Error, decoded message length too large: ";
/// The start of tonic's message for a response over the encoding limit.
const TONIC_RESPONSE_TOO_LARGE: &str = "Error, encoded message length too large: ";
/// The start of tonic-prost's message for a message it cannot decode (prost's
/// `DecodeError` display).
const PROST_UNDECODABLE: &str = "failed to decode Protobuf message: ";

/// The layer: one per server, given to `Server::builder().layer(..)`.
#[derive(Debug, Clone, Copy, Default)]
pub struct RefusalLayer {
    setting: Option<&'static str>,
}

impl RefusalLayer {
    /// `setting`: the server setting that raises its limit, named in the message
    /// (`None`: the limit is fixed).
    pub fn new(setting: Option<&'static str>) -> RefusalLayer {
        RefusalLayer { setting }
    }
}

impl<S> Layer<S> for RefusalLayer {
    type Service = RefusalService<S>;

    fn layer(&self, inner: S) -> RefusalService<S> {
        RefusalService {
            inner,
            setting: self.setting,
        }
    }
}

/// The service [`RefusalLayer`] wraps around a server's routes.
#[derive(Debug, Clone)]
pub struct RefusalService<S> {
    inner: S,
    setting: Option<&'static str>,
}

impl<S, ReqBody, ResBody> Service<http::Request<ReqBody>> for RefusalService<S>
where
    S: Service<http::Request<ReqBody>, Response = http::Response<ResBody>>,
    S::Future: Send + 'static,
{
    type Response = http::Response<RefusalBody<ResBody>>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<ReqBody>) -> Self::Future {
        let path: Arc<str> = req.uri().path().into();
        let setting = self.setting;
        let fut = self.inner.call(req);
        Box::pin(async move {
            let mut response = fut.await?;
            rewrite(&path, setting, response.headers_mut());
            Ok(response.map(|inner| RefusalBody {
                inner,
                path,
                setting,
            }))
        })
    }
}

/// A response body whose trailers go through the same rewrite as the headers (a
/// response message over the limit is reported there).
#[derive(Debug)]
pub struct RefusalBody<B> {
    inner: B,
    path: Arc<str>,
    setting: Option<&'static str>,
}

/// An empty body (what the auth layer answers a refused call with).
impl<B: Default> Default for RefusalBody<B> {
    fn default() -> Self {
        RefusalBody {
            inner: B::default(),
            path: Arc::from(""),
            setting: None,
        }
    }
}

impl<B> http_body::Body for RefusalBody<B>
where
    B: http_body::Body + Unpin,
{
    type Data = B::Data;
    type Error = B::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        let this = &mut *self;
        let polled = Pin::new(&mut this.inner).poll_frame(cx);
        if let Poll::Ready(Some(Ok(frame))) = polled {
            let mut frame = frame;
            if let Some(trailers) = frame.trailers_mut() {
                rewrite(&this.path, this.setting, trailers);
            }
            return Poll::Ready(Some(Ok(frame)));
        }
        polled
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

/// Rewrite tonic's own refusals in `headers` (the headers of a trailers-only answer, or
/// trailers, of a call to `path`): OUT_OF_RANGE "too large" to RESOURCE_EXHAUSTED,
/// naming `setting` if the limit has one; INTERNAL "failed to decode" to
/// INVALID_ARGUMENT. Leave anything else alone.
fn rewrite(path: &str, setting: Option<&str>, headers: &mut http::HeaderMap) {
    let Some(code) = headers
        .get("grpc-status")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<i32>().ok())
        .map(Code::from_i32)
    else {
        return;
    };
    if !matches!(code, Code::OutOfRange | Code::Internal) {
        return;
    }
    let Some(tonic_message) = headers
        .get("grpc-message")
        .and_then(|v| v.to_str().ok())
        .map(decode_percent)
    else {
        return;
    };
    let Some((code, message)) = refusal(path, setting, code, &tonic_message) else {
        return;
    };
    headers.insert("grpc-status", HeaderValue::from(code as i32));
    if let Ok(v) = HeaderValue::from_str(&encode_percent(&message)) {
        headers.insert("grpc-message", v);
    }
}

/// The code and sentence for tonic's `code` and `tonic_message` on a call to `path`, if
/// it is one of tonic's own refusals.
fn refusal(
    path: &str,
    setting: Option<&str>,
    code: Code,
    tonic_message: &str,
) -> Option<(Code, String)> {
    let raise = match setting {
        Some(s) => format!(" or raise the server's {s}"),
        None => " (this server's limit is fixed)".to_owned(),
    };
    match code {
        Code::OutOfRange => {
            if let Some(sizes) = tonic_message.strip_prefix(TONIC_REQUEST_TOO_LARGE) {
                Some((
                    Code::ResourceExhausted,
                    format!(
                        "{path}: the request is too large ({sizes}); send less per call{raise}"
                    ),
                ))
            } else {
                tonic_message
                    .strip_prefix(TONIC_RESPONSE_TOO_LARGE)
                    .map(|sizes| {
                        (
                            Code::ResourceExhausted,
                            format!(
                                "{path}: the response would be too large ({sizes}); ask for less \
                                 per call (fewer rows, a smaller limit){raise}"
                            ),
                        )
                    })
            }
        }
        Code::Internal => tonic_message.strip_prefix(PROST_UNDECODABLE).map(|why| {
            (
                Code::InvalidArgument,
                format!(
                    "{path}: the request is not a valid protobuf message of this method ({why}); \
                     send one encoded from the flapfarm.v1 protos"
                ),
            )
        }),
        _ => None,
    }
}

/// Undo the gRPC `grpc-message` percent-encoding (bytes outside 0x20–0x7E and `%`).
fn decode_percent(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = |b: u8| char::from(b).to_digit(16);
        if bytes[i] == b'%'
            && let (Some(Some(h)), Some(Some(l))) = (
                bytes.get(i + 1).map(|&b| hex(b)),
                bytes.get(i + 2).map(|&b| hex(b)),
            )
        {
            out.push((h * 16 + l) as u8);
            i += 3;
            continue;
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The gRPC `grpc-message` percent-encoding of `s`.
fn encode_percent(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if (0x20..=0x7e).contains(&b) && b != b'%' {
            out.push(char::from(b));
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(status: Code, message: &str) -> http::HeaderMap {
        let mut h = http::HeaderMap::new();
        h.insert("grpc-status", HeaderValue::from(status as i32));
        h.insert(
            "grpc-message",
            HeaderValue::from_str(&encode_percent(message)).expect("ascii"),
        );
        h
    }

    #[test]
    fn tonics_too_large_answer_becomes_resource_exhausted() {
        let mut h = headers(
            Code::OutOfRange,
            "Error, decoded message length too large: found 33554450 bytes, the limit is: 16777216 bytes",
        );
        rewrite(
            "/flapfarm.v1.CampaignService/SubmitCampaign",
            Some("limits.max_message_mib"),
            &mut h,
        );
        assert_eq!(h["grpc-status"], "8");
        let m = decode_percent(h["grpc-message"].to_str().expect("ascii"));
        assert!(
            m.starts_with("/flapfarm.v1.CampaignService/SubmitCampaign: "),
            "{m}"
        );
        assert!(
            m.contains("found 33554450 bytes, the limit is: 16777216 bytes"),
            "{m}"
        );
        assert!(m.contains("limits.max_message_mib"), "{m}");
        let mut h = headers(
            Code::OutOfRange,
            "Error, encoded message length too large: found 20000000 bytes, the limit is: 16777216 bytes",
        );
        rewrite("/flapfarm.v1.QueryService/Query", None, &mut h);
        assert_eq!(h["grpc-status"], "8");
        let m = decode_percent(h["grpc-message"].to_str().expect("ascii"));
        assert!(
            m.contains("response would be too large (found 20000000"),
            "{m}"
        );
        assert!(m.ends_with("(this server's limit is fixed)"), "{m}");
    }

    #[test]
    fn an_undecodable_request_becomes_invalid_argument() {
        let mut h = headers(
            Code::Internal,
            "failed to decode Protobuf message: RegisterRequest.hostname: invalid string value: data is not UTF-8 encoded",
        );
        rewrite("/flapfarm.v1.WorkerService/Register", None, &mut h);
        assert_eq!(h["grpc-status"], "3");
        let m = decode_percent(h["grpc-message"].to_str().expect("ascii"));
        assert!(
            m.starts_with("/flapfarm.v1.WorkerService/Register: "),
            "{m}"
        );
        assert!(m.contains("RegisterRequest.hostname"), "{m}");
        assert!(m.contains("not UTF-8"), "{m}");
    }

    #[test]
    fn other_answers_pass_untouched() {
        // A handler's own OUT_OF_RANGE, and the too-large text under another code.
        for (code, msg) in [
            (Code::OutOfRange, "generation 7 is past the campaign's last"),
            (
                Code::Internal,
                "Error, decoded message length too large: found 9 bytes",
            ),
            (Code::Internal, "internal error: a task died"),
            (
                Code::Unknown,
                "failed to decode Protobuf message: buffer underflow",
            ),
            (Code::Ok, ""),
        ] {
            let mut h = headers(code, msg);
            let before = h.clone();
            rewrite("/x/y", None, &mut h);
            assert_eq!(h, before, "{code:?} {msg}");
        }
        let mut none = http::HeaderMap::new();
        rewrite("/x/y", None, &mut none);
        assert!(none.is_empty());
    }

    #[test]
    fn percent_coding_round_trips() {
        for s in ["plain text", "50% of ünïcode\n", "%zz and a trailing %", ""] {
            assert_eq!(decode_percent(&encode_percent(s)), s);
        }
        assert_eq!(decode_percent("a%20b%2"), "a b%2");
    }
}

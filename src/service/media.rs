//! Content negotiation: which of the offered stream formats the `Accept` header asks for,
//! and whether a body is JSON (`Content-Type`).

use super::error::ApiError;
use axum::http::HeaderValue;

/// The encodings of an event stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// One JSON event per line (the default).
    Ndjson,
    /// Server-sent events: `event: <name>` and `data: <json>`.
    Sse,
    /// One document `{"events":[...]}`.
    Json,
    /// The samples as a table.
    Csv,
}

impl Format {
    pub fn media_type(self) -> &'static str {
        match self {
            Format::Ndjson => "application/x-ndjson",
            Format::Sse => "text/event-stream",
            Format::Json => "application/json",
            Format::Csv => "text/csv",
        }
    }
}

/// What `POST /v1/runs` offers, the default first.
pub const RUN_FORMATS: &[Format] = &[Format::Ndjson, Format::Sse, Format::Json, Format::Csv];
/// What `POST /v1/modes` offers (no samples, so no CSV).
pub const MODES_FORMATS: &[Format] = &[Format::Ndjson, Format::Sse, Format::Json];

/// One media range of an Accept header with its weight.
struct Range<'a> {
    kind: &'a str,
    subtype: &'a str,
    q: f32,
}

fn parse_range(item: &str) -> Option<Range<'_>> {
    let mut parts = item.split(';');
    let (kind, subtype) = parts.next()?.trim().split_once('/')?;
    let mut q = 1.0;
    for p in parts {
        if let Some((k, v)) = p.split_once('=') {
            if k.trim().eq_ignore_ascii_case("q") {
                q = v
                    .trim()
                    .parse::<f32>()
                    .ok()
                    .filter(|q| (0.0..=1.0).contains(q))?;
            }
        }
    }
    Some(Range {
        kind: kind.trim(),
        subtype: subtype.trim(),
        q,
    })
}

/// Specificity of `range` for `media` (2 exact, 1 `type/*`, 0 `*/*`), None when it does
/// not match.
fn specificity(range: &Range<'_>, media: &str) -> Option<u8> {
    let (kind, subtype) = media.split_once('/')?;
    match (range.kind, range.subtype) {
        ("*", "*") => Some(0),
        (k, "*") if k.eq_ignore_ascii_case(kind) => Some(1),
        (k, s) if k.eq_ignore_ascii_case(kind) && s.eq_ignore_ascii_case(subtype) => Some(2),
        _ => None,
    }
}

/// The offered format the client prefers (RFC 9110 §12.5.1: the most specific matching
/// range sets a type's weight; ties go to the order of `offered`). No header, an empty
/// one or `*/*` gives the first offered.
pub fn negotiate(accept: Option<&HeaderValue>, offered: &[Format]) -> Result<Format, ApiError> {
    let not_acceptable = || ApiError::NotAcceptable {
        offered: offered.iter().map(|f| f.media_type()).collect(),
    };
    let Some(&first) = offered.first() else {
        return Err(not_acceptable());
    };
    let text = match accept.map(|h| h.to_str()) {
        None => return Ok(first),
        Some(Ok(t)) if t.trim().is_empty() => return Ok(first),
        Some(Ok(t)) => t,
        Some(Err(_)) => return Err(not_acceptable()),
    };
    let ranges: Vec<Range<'_>> = text.split(',').filter_map(parse_range).collect();
    let weight = |f: Format| -> f32 {
        ranges
            .iter()
            .filter_map(|r| specificity(r, f.media_type()).map(|s| (s, r.q)))
            .max_by_key(|(s, _)| *s)
            .map_or(0.0, |(_, q)| q)
    };
    let mut best: Option<(Format, f32)> = None;
    for &f in offered {
        let w = weight(f);
        if w > 0.0 && best.is_none_or(|(_, b)| w > b) {
            best = Some((f, w));
        }
    }
    best.map(|(f, _)| f).ok_or_else(not_acceptable)
}

/// Whether a `Content-Type` names JSON (`application/json`, parameters allowed).
pub fn is_json(content_type: Option<&HeaderValue>) -> bool {
    content_type
        .and_then(|h| h.to_str().ok())
        .and_then(|t| t.split(';').next())
        .is_some_and(|essence| essence.trim().eq_ignore_ascii_case("application/json"))
}

/// A JSON body as this service reads it: `application/json`, in UTF-8 (a `charset`
/// parameter other than UTF-8 is refused rather than misread), not content-coded (no
/// `Content-Encoding` but `identity`). Every refusal is 415.
pub fn check_json_body(
    content_type: Option<&HeaderValue>,
    content_encoding: Option<&HeaderValue>,
) -> Result<(), ApiError> {
    let got = || content_type.and_then(|h| h.to_str().ok()).map(String::from);
    if !is_json(content_type) {
        return Err(ApiError::UnsupportedMediaType { got: got() });
    }
    let text = content_type.and_then(|h| h.to_str().ok()).unwrap_or("");
    for param in text.split(';').skip(1) {
        let Some((k, v)) = param.split_once('=') else {
            continue;
        };
        if k.trim().eq_ignore_ascii_case("charset") {
            let v = v.trim().trim_matches('"');
            if !(v.eq_ignore_ascii_case("utf-8") || v.eq_ignore_ascii_case("utf8")) {
                return Err(ApiError::UnsupportedCharset { got: v.to_string() });
            }
        }
    }
    if let Some(enc) = content_encoding {
        let text = enc.to_str().unwrap_or("?");
        let identity = text
            .split(',')
            .all(|c| c.trim().is_empty() || c.trim().eq_ignore_ascii_case("identity"));
        if !identity {
            return Err(ApiError::UnsupportedEncoding {
                got: text.to_string(),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pick(accept: &str) -> Result<Format, ApiError> {
        negotiate(Some(&HeaderValue::from_str(accept).unwrap()), RUN_FORMATS)
    }

    #[test]
    fn accept_header_picks_the_preferred_offered_format() {
        assert_eq!(negotiate(None, RUN_FORMATS), Ok(Format::Ndjson));
        assert_eq!(pick("*/*"), Ok(Format::Ndjson));
        assert_eq!(pick("text/csv"), Ok(Format::Csv));
        assert_eq!(pick("text/*"), Ok(Format::Sse));
        assert_eq!(pick("application/json, text/csv;q=0.5"), Ok(Format::Json));
        assert_eq!(
            pick("application/json;q=0.2, text/csv;q=0.5"),
            Ok(Format::Csv)
        );
        assert_eq!(pick("text/event-stream, */*;q=0.1"), Ok(Format::Sse));
        assert_eq!(pick("*/*, application/x-ndjson;q=0"), Ok(Format::Sse));
        assert!(pick("image/png").is_err());
        assert!(pick("application/x-ndjson;q=0").is_err());
        assert!(negotiate(Some(&HeaderValue::from_static("text/csv")), MODES_FORMATS).is_err());
    }

    #[test]
    fn content_type_must_be_json() {
        assert!(is_json(Some(&HeaderValue::from_static("application/json"))));
        assert!(is_json(Some(&HeaderValue::from_static(
            "Application/JSON; charset=utf-8"
        ))));
        assert!(!is_json(Some(&HeaderValue::from_static("text/plain"))));
        assert!(!is_json(None));
    }

    #[test]
    fn charsets_other_than_utf8_and_content_codings_are_refused() {
        let h = HeaderValue::from_static;
        assert!(check_json_body(Some(&h("application/json; charset=UTF-8")), None).is_ok());
        assert!(check_json_body(Some(&h("application/json")), Some(&h("identity"))).is_ok());
        assert!(matches!(
            check_json_body(Some(&h("application/json; charset=utf-16")), None),
            Err(ApiError::UnsupportedCharset { .. })
        ));
        for enc in ["gzip", "br", "identity, gzip"] {
            assert!(matches!(
                check_json_body(Some(&h("application/json")), Some(&h(enc))),
                Err(ApiError::UnsupportedEncoding { .. })
            ));
        }
    }
}

//! Events to bytes, one encoder per media type. Each event is written whole, so a chunk
//! boundary never splits a line (NDJSON, CSV) or a message (SSE).

use super::media::Format;
use crate::events::{ErrorEvent, Event};
use std::io::Write;

/// Writes a stream of events in one format: `start`, `event` × N, `finish`.
#[derive(Debug)]
pub struct Encoder {
    format: Format,
    /// CSV: coordinate names, and whether the direct solution has columns.
    coordinates: Vec<String>,
    direct: bool,
    /// JSON: no event written yet (no comma before the next).
    first: bool,
}

/// A failure the format cannot carry (CSV has no place for an `error` event): the body
/// must end abnormally so that the client does not take a truncated table for a whole one.
#[derive(Debug, Clone, PartialEq)]
pub struct Unrepresentable(pub ErrorEvent);

impl Encoder {
    /// `coordinates` and `direct` shape the CSV header; the other formats ignore them.
    pub fn new(format: Format, coordinates: Vec<String>, direct: bool) -> Encoder {
        Encoder {
            format,
            coordinates,
            direct,
            first: true,
        }
    }

    /// What precedes the first event.
    pub fn start(&mut self, out: &mut Vec<u8>) {
        match self.format {
            Format::Json => out.extend_from_slice(b"{\"events\":["),
            Format::Csv => {
                out.push(b't');
                for prefix in ["exact", "direct"] {
                    if prefix == "direct" && !self.direct {
                        continue;
                    }
                    for c in &self.coordinates {
                        let _ = write!(out, ",{prefix}.{c}");
                    }
                }
                out.push(b'\n');
            }
            Format::Ndjson | Format::Sse => {}
        }
    }

    pub fn event(&mut self, ev: &Event, out: &mut Vec<u8>) -> Result<(), Unrepresentable> {
        match self.format {
            Format::Ndjson => {
                ev.write_json(out);
                out.push(b'\n');
            }
            Format::Sse => {
                let _ = write!(out, "event: {}\ndata: ", ev.name());
                ev.write_json(out);
                out.extend_from_slice(b"\n\n");
            }
            // One document read when the run is over: progress has nothing to say there.
            Format::Json if matches!(ev, Event::Progress(_)) => {}
            Format::Json => {
                if !self.first {
                    out.push(b',');
                }
                self.first = false;
                ev.write_json(out);
            }
            Format::Csv => match ev {
                Event::Sample(s) => {
                    write_number(out, s.t);
                    for v in &s.exact {
                        out.push(b',');
                        write_number(out, *v);
                    }
                    if self.direct {
                        let direct = s.direct.as_deref().unwrap_or(&[]);
                        for i in 0..self.coordinates.len() {
                            out.push(b',');
                            if let Some(v) = direct.get(i) {
                                write_number(out, *v);
                            }
                        }
                    }
                    out.push(b'\n');
                }
                Event::Error(e) => return Err(Unrepresentable(e.clone())),
                _ => {}
            },
        }
        Ok(())
    }

    /// What follows the last event.
    pub fn finish(&mut self, out: &mut Vec<u8>) {
        if self.format == Format::Json {
            out.extend_from_slice(b"]}");
        }
    }
}

/// The shortest representation that round-trips, as in the JSON formats.
fn write_number(out: &mut Vec<u8>, v: f64) {
    if v.is_finite() {
        crate::events::write_f64(out, v);
    } else {
        let _ = write!(out, "{v}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::SampleEvent;

    fn sample(t: f64) -> Event {
        Event::Sample(SampleEvent {
            t,
            nonlinear: None,
            exact: vec![0.5, -1e-300],
            direct: Some(vec![0.25, 2.0]),
            far_track_n: None,
            near_track_n: None,
        })
    }

    fn encode(format: Format, events: &[Event]) -> String {
        let mut e = Encoder::new(format, vec!["x1".into(), "x2".into()], true);
        let mut out = Vec::new();
        e.start(&mut out);
        for ev in events {
            e.event(ev, &mut out).unwrap();
        }
        e.finish(&mut out);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn csv_has_a_header_and_one_row_per_sample() {
        let text = encode(Format::Csv, &[sample(0.0), sample(0.01)]);
        assert_eq!(
            text,
            "t,exact.x1,exact.x2,direct.x1,direct.x2\n0.0,0.5,-1e-300,0.25,2.0\n0.01,0.5,-1e-300,0.25,2.0\n"
        );
    }

    #[test]
    fn json_is_one_document_and_sse_names_each_event() {
        let text = encode(Format::Json, &[sample(0.0), sample(0.01)]);
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(doc["events"].as_array().map(Vec::len), Some(2));
        let sse = encode(Format::Sse, &[sample(0.0)]);
        assert!(sse.starts_with("event: sample\ndata: {\"event\":\"sample\""));
        assert!(sse.ends_with("}\n\n"));
        let ndjson = encode(Format::Ndjson, &[sample(0.0), sample(0.01)]);
        assert_eq!(ndjson.lines().count(), 2);
    }
}

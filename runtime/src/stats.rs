//! The `stats` service: each node's latency histograms per report interval, encoded so a
//! profiler can merge the intervals of any window exactly (HdrHistogram's V2 encoding; the
//! layout is [`parta_schemas::StatsHeader`]'s).

use hdrhistogram::Histogram;
use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
use parta_schemas::topics::{MAX_STATS_BYTES, StatsTopic};
use parta_schemas::{
    MAX_STAGES, StageHistogram, StageKind, StatsHeader, name_from_wire, wire_name,
};
use tracing::warn;

use crate::{Publisher, Runtime, RuntimeError, now_ns};

/// One stage to report: what it measures, the topic it is about, its interval's histogram.
#[derive(Clone, Copy)]
pub struct Stage<'h> {
    /// What the histogram measures.
    pub kind: StageKind,
    /// The topic the stage is about (the output of a compute stage, the input of a receive).
    pub topic: &'static str,
    /// Nanosecond durations of the interval.
    pub histogram: &'h Histogram<u64>,
}

/// A stage read back from a `stats` message.
#[derive(Debug, Clone)]
pub struct DecodedStage {
    /// What the histogram measures.
    pub kind: StageKind,
    /// The topic the stage is about.
    pub topic: String,
    /// Nanosecond durations of the interval.
    pub histogram: Histogram<u64>,
}

/// Why a `stats` payload could not be read.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    /// More stages than a message holds.
    #[error("stats: {0} stages, a message holds at most {MAX_STAGES}")]
    TooManyStages(usize),
    /// The encoded histograms exceed the payload capacity.
    #[error("stats: the histograms need {0} bytes, a message holds {MAX_STATS_BYTES}")]
    TooLarge(usize),
    /// A histogram could not be encoded.
    #[error("stats: encoding the {topic} histogram failed: {detail}")]
    Encode {
        /// The stage's topic.
        topic: String,
        /// The encoder's error.
        detail: String,
    },
    /// A stage's bytes are not a V2 histogram (or its name is not UTF-8).
    #[error("stats: stage {index} ({topic}) is not a valid histogram: {detail}")]
    Decode {
        /// Stage index.
        index: usize,
        /// The stage's topic.
        topic: String,
        /// The decoder's error.
        detail: String,
    },
}

/// Encodes `stages` into `header` and `payload` (cleared first): the body of one `stats`
/// message.
pub fn encode(
    stages: &[Stage<'_>],
    header: &mut StatsHeader,
    payload: &mut Vec<u8>,
) -> Result<(), StatsError> {
    if stages.len() > MAX_STAGES {
        return Err(StatsError::TooManyStages(stages.len()));
    }
    payload.clear();
    let mut serializer = V2Serializer::new();
    for (slot, stage) in header.stages.iter_mut().zip(stages) {
        let offset = payload.len();
        serializer
            .serialize(stage.histogram, payload)
            .map_err(|e| StatsError::Encode {
                topic: stage.topic.to_string(),
                detail: format!("{e:?}"),
            })?;
        *slot = StageHistogram {
            name: wire_name(stage.topic),
            kind: stage.kind as u8,
            offset: offset as u32,
            len: (payload.len() - offset) as u32,
            count: stage.histogram.len(),
            ..Default::default()
        };
    }
    if payload.len() > MAX_STATS_BYTES {
        return Err(StatsError::TooLarge(payload.len()));
    }
    header.stage_count = stages.len() as u32;
    Ok(())
}

/// Reads every stage of a validated `stats` message.
pub fn decode(header: &StatsHeader, payload: &[u8]) -> Result<Vec<DecodedStage>, StatsError> {
    let count = header.stage_count as usize;
    if count > MAX_STAGES {
        return Err(StatsError::TooManyStages(count));
    }
    let mut deserializer = Deserializer::new();
    header.stages[..count]
        .iter()
        .enumerate()
        .map(|(index, stage)| {
            let topic = name_from_wire(&stage.name)
                .map_err(|e| StatsError::Decode {
                    index,
                    topic: String::new(),
                    detail: e.to_string(),
                })?
                .to_string();
            let fail = |detail: String| StatsError::Decode {
                index,
                topic: topic.clone(),
                detail,
            };
            let kind = StageKind::try_from(stage.kind)
                .map_err(|k| fail(format!("unknown stage kind {k}")))?;
            let start = stage.offset as usize;
            let bytes = start
                .checked_add(stage.len as usize)
                .and_then(|end| payload.get(start..end))
                .ok_or_else(|| fail("outside the payload".into()))?;
            let histogram: Histogram<u64> = deserializer
                .deserialize(&mut &bytes[..])
                .map_err(|e| fail(format!("{e:?}")))?;
            if histogram.len() != stage.count {
                return Err(fail(format!(
                    "holds {} values, the header says {}",
                    histogram.len(),
                    stage.count
                )));
            }
            Ok(DecodedStage {
                kind,
                topic,
                histogram,
            })
        })
        .collect()
}

/// Publishes a node's `stats`: one message per report interval.
pub struct StatsReporter {
    publisher: Publisher<StatsTopic>,
    node: [u8; parta_schemas::WIRE_NAME_LEN],
    interval_start_ns: u64,
    payload: Vec<u8>,
}

impl StatsReporter {
    /// Opens the `stats` publisher for this node; the first interval starts now.
    pub fn new(rt: &Runtime) -> Result<Self, RuntimeError> {
        Ok(Self {
            publisher: rt.publisher::<StatsTopic>().create()?,
            node: wire_name(rt.name()),
            interval_start_ns: now_ns(),
            payload: Vec::with_capacity(MAX_STATS_BYTES),
        })
    }

    /// Ends the interval: publishes `stages` (the interval's histograms) and starts the next
    /// interval. A failure is logged; statistics are never worth stopping a node for.
    pub fn publish(&mut self, stages: &[Stage<'_>]) {
        let end = now_ns();
        let mut header = StatsHeader {
            node: self.node,
            pid: std::process::id(),
            interval_start_ns: self.interval_start_ns,
            interval_end_ns: end,
            ..Default::default()
        };
        self.interval_start_ns = end;
        if let Err(e) = encode(stages, &mut header, &mut self.payload) {
            warn!("stats not published: {e}");
            return;
        }
        if let Err(e) = self.publisher.publish_copy(header, &self.payload, end) {
            warn!("stats not published: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parta_schemas::Topic;

    fn filled(values: &[u64]) -> Histogram<u64> {
        let mut h = crate::kit::histogram();
        for &v in values {
            h.record(v).unwrap();
        }
        h
    }

    #[test]
    fn stages_round_trip_and_merge_exactly() {
        let compute = filled(&[1_000, 2_000, 3_000_000, 7]);
        let receive = filled(&[50_000; 9]);
        let empty = crate::kit::histogram();
        let stages = [
            Stage {
                kind: StageKind::Compute,
                topic: "perception/parts",
                histogram: &compute,
            },
            Stage {
                kind: StageKind::Receive,
                topic: "perception/cloud",
                histogram: &receive,
            },
            Stage {
                kind: StageKind::Receive,
                topic: "robot/state",
                histogram: &empty,
            },
        ];
        let mut header = StatsHeader {
            message: parta_schemas::MessageHeader::new(0, 1, 2),
            ..Default::default()
        };
        let mut payload = Vec::new();
        encode(&stages, &mut header, &mut payload).unwrap();
        assert_eq!(header.stage_count, 3);
        assert_eq!(header.stages[1].count, 9);
        assert_eq!(StatsTopic::validate(&header, &payload), Ok(()));
        let decoded = decode(&header, &payload).unwrap();
        assert_eq!(decoded.len(), 3);
        assert_eq!(decoded[0].kind, StageKind::Compute);
        assert_eq!(decoded[0].topic, "perception/parts");
        assert_eq!(decoded[0].histogram, compute);
        assert_eq!(decoded[1].topic, "perception/cloud");
        assert_eq!(decoded[1].histogram, receive);
        assert!(decoded[2].histogram.is_empty());
        // Two intervals merged give the histogram of their union.
        let mut merged = decoded[0].histogram.clone();
        merged.add(&decoded[1].histogram).unwrap();
        assert_eq!(merged.len(), 13);
        assert_eq!(merged.max(), compute.max());
    }

    #[test]
    fn corrupt_or_miscounted_stages_name_the_stage() {
        let compute = filled(&[1_000, 2_000]);
        let stages = [Stage {
            kind: StageKind::Compute,
            topic: "perception/cloud",
            histogram: &compute,
        }];
        let mut header = StatsHeader::default();
        let mut payload = Vec::new();
        encode(&stages, &mut header, &mut payload).unwrap();
        let mut corrupt = payload.clone();
        corrupt[0] ^= 0xff; // the V2 cookie
        let err = decode(&header, &corrupt).unwrap_err().to_string();
        assert!(err.contains("stage 0 (perception/cloud)"), "{err}");
        let mut miscounted = header;
        miscounted.stages[0].count = 3;
        let err = decode(&miscounted, &payload).unwrap_err().to_string();
        assert!(err.contains("holds 2 values, the header says 3"), "{err}");
        let mut outside = header;
        outside.stages[0].len += 1;
        let err = decode(&outside, &payload).unwrap_err().to_string();
        assert!(err.contains("outside the payload"), "{err}");
        let too_many = vec![stages[0]; MAX_STAGES + 1];
        assert!(matches!(
            encode(&too_many, &mut header, &mut payload),
            Err(StatsError::TooManyStages(9))
        ));
    }
}

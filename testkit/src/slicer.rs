//! [`FakeSlicer`]: the Slicer link of the tests that script what Slicer says and check
//! what it was told.

use crate::{Journal, lock};
use nalgebra::Point3;
use navtwin_core::{DeviceError, PeerId, Pose, Received, SlicerLink, SlicerMessage};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// What a [`FakeSlicer`] was sent.
#[derive(Debug, Clone, PartialEq)]
pub enum Sent {
    /// A transform or a point set, as the message Slicer receives.
    Message(SlicerMessage),
    /// A status.
    Status {
        /// Its device name.
        name: String,
        /// The code (1 = OK).
        code: u16,
        /// The message.
        message: String,
    },
}

/// The messages of the polls after the script, by the poll's number (1 for the first).
type Stream = Box<dyn FnMut(u64) -> Vec<SlicerMessage> + Send>;

#[derive(Default)]
struct Inner {
    script: VecDeque<Result<Vec<Received>, DeviceError>>,
    stream: Option<Stream>,
    polls: u64,
    sent: Vec<Sent>,
    journal: Option<Journal>,
}

impl Inner {
    fn send(&mut self, sent: Sent) {
        if let Some(j) = &self.journal {
            j.note(match &sent {
                Sent::Message(SlicerMessage::Transform { name, .. }) => {
                    format!("slicer transform {name}")
                }
                Sent::Message(SlicerMessage::Points { name, .. }) => {
                    format!("slicer points {name}")
                }
                Sent::Message(SlicerMessage::Text { name, .. }) => format!("slicer text {name}"),
                Sent::Status { code, .. } => format!("slicer status {code}"),
            });
        }
        self.sent.push(sent);
    }
}

/// A Slicer link for tests: each poll returns the next scripted poll
/// ([`FakeSlicer::then`]), once the script is done a stream's messages
/// ([`FakeSlicer::streaming`]) or nothing; every transform, point set and status sent
/// is recorded. Clones share one link: the test keeps a clone to script and inspect the
/// one it hands to the code under test.
#[derive(Clone, Default)]
pub struct FakeSlicer(Arc<Mutex<Inner>>);

impl FakeSlicer {
    /// A link that says nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// After the script, poll `n` (counting every poll from 1) returns `stream(n)`.
    pub fn streaming(self, stream: impl FnMut(u64) -> Vec<SlicerMessage> + Send + 'static) -> Self {
        lock(&self.0).stream = Some(Box::new(stream));
        self
    }

    /// Writing each message sent to `journal`: "slicer transform NAME", "slicer points
    /// NAME", "slicer status CODE".
    pub fn journal(self, journal: &Journal) -> Self {
        lock(&self.0).journal = Some(journal.clone());
        self
    }

    /// Appends a poll to the script: these messages (from no particular connection) or
    /// this error.
    pub fn then(&self, poll: Result<Vec<SlicerMessage>, DeviceError>) {
        self.then_from(None, poll);
    }

    /// Appends a poll to the script, its messages as come on connection `peer`.
    pub fn then_from(&self, peer: Option<PeerId>, poll: Result<Vec<SlicerMessage>, DeviceError>) {
        let tagged = poll.map(|ms| {
            ms.into_iter()
                .map(|message| Received { peer, message })
                .collect()
        });
        lock(&self.0).script.push_back(tagged);
    }

    /// Everything sent, in order.
    pub fn sent(&self) -> Vec<Sent> {
        lock(&self.0).sent.clone()
    }

    /// The statuses sent, (code, message), in order.
    pub fn statuses(&self) -> Vec<(u16, String)> {
        lock(&self.0)
            .sent
            .iter()
            .filter_map(|s| match s {
                Sent::Status { code, message, .. } => Some((*code, message.clone())),
                _ => None,
            })
            .collect()
    }

    /// True when a status sent contains `text`.
    pub fn said(&self, text: &str) -> bool {
        self.statuses().iter().any(|(_, m)| m.contains(text))
    }

    /// How many polls were answered.
    pub fn polls(&self) -> u64 {
        lock(&self.0).polls
    }
}

impl SlicerLink for FakeSlicer {
    fn send_transform(&mut self, name: &str, pose: &Pose) -> Result<(), DeviceError> {
        lock(&self.0).send(Sent::Message(SlicerMessage::Transform {
            name: name.to_owned(),
            pose: *pose,
        }));
        Ok(())
    }

    fn send_points(&mut self, name: &str, points: &[Point3<f64>]) -> Result<(), DeviceError> {
        lock(&self.0).send(Sent::Message(SlicerMessage::Points {
            name: name.to_owned(),
            points: points.to_vec(),
        }));
        Ok(())
    }

    fn send_status(&mut self, name: &str, code: u16, message: &str) -> Result<(), DeviceError> {
        lock(&self.0).send(Sent::Status {
            name: name.to_owned(),
            code,
            message: message.to_owned(),
        });
        Ok(())
    }

    fn poll(&mut self) -> Result<Vec<SlicerMessage>, DeviceError> {
        Ok(self.poll_from()?.into_iter().map(|r| r.message).collect())
    }

    fn poll_from(&mut self) -> Result<Vec<Received>, DeviceError> {
        let mut g = lock(&self.0);
        g.polls += 1;
        if let Some(poll) = g.script.pop_front() {
            return poll;
        }
        let n = g.polls;
        Ok(g.stream.as_mut().map_or_else(Vec::new, |s| {
            s(n).into_iter()
                .map(|message| Received {
                    peer: None,
                    message,
                })
                .collect()
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(t: &str) -> SlicerMessage {
        SlicerMessage::Text {
            name: "Go".into(),
            text: t.into(),
        }
    }

    #[test]
    fn it_plays_the_script_then_the_stream_and_records_what_it_is_sent() -> Result<(), DeviceError>
    {
        let fake = FakeSlicer::new().streaming(|n| vec![text(&n.to_string())]);
        fake.then(Ok(vec![text("a")]));
        fake.then_from(Some(PeerId(7)), Err(crate::robot::tests::lost()));
        let mut link = fake.clone();
        assert_eq!(link.poll()?, vec![text("a")]);
        assert!(link.poll_from().is_err());
        assert_eq!(link.poll()?, vec![text("3")]);
        link.send_status("S", 1, "all well")?;
        link.send_transform("T", &Pose::identity())?;
        assert!(fake.said("well") && !fake.said("ill"));
        assert_eq!(fake.statuses(), vec![(1, "all well".to_string())]);
        assert_eq!(fake.sent().len(), 2);
        assert_eq!(fake.polls(), 3);
        Ok(())
    }
}

//! One transport trait, three backends (SPEC §2.5): `local` (threads in one
//! process), `iceoryx2` (processes on one host, shared memory) and `ros2`
//! (ros2-client over RustDDS). Every backend carries the same CDR bytes;
//! typed publishers and subscribers on top fill in headers, number
//! messages and decode, logging (never panicking on) bad input.

pub mod iceoryx2;
pub mod local;
pub mod ros2;
pub mod topics;
pub mod typed;

use std::time::Duration;

pub use topics::{Qos, Topic};
pub use typed::{Publisher, Subscriber};

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("transport {backend}: topic {topic}: {message}")]
    Backend {
        backend: &'static str,
        topic: String,
        message: String,
    },
    #[error("topic {topic}: message of {size} bytes exceeds the {max}-byte limit")]
    TooLarge {
        topic: String,
        size: usize,
        max: usize,
    },
    #[error("transport closed")]
    Closed,
}

/// Largest message any backend accepts (weights of a paper-scale CNN are
/// ~17 MB; the limit guards receivers against absurd allocations).
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// Publishes raw bytes on one topic: a CDR message, i.e. the 4-byte
/// encapsulation header and the body (DDS may pad the body to a multiple
/// of 4 bytes; decoders accept up to 3 trailing bytes).
pub trait RawPublisher: Send {
    fn publish(&mut self, bytes: &[u8]) -> Result<(), TransportError>;
}

/// Receives raw bytes from one topic, in publication order per publisher.
pub trait RawSubscriber: Send {
    /// The next message, waiting at most `timeout`; `None` on timeout.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError>;
    /// The next message if one is waiting.
    fn try_recv(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        self.recv_timeout(Duration::ZERO)
    }
    /// The next message if one is waiting, copied out only if `want`
    /// accepts its bytes (`Some(None)`: one was there and was skipped).
    /// Lets a recorder look at each 1 MB weights message in place.
    fn try_recv_if(
        &mut self,
        want: &mut dyn FnMut(&[u8]) -> bool,
    ) -> Result<Option<Option<Vec<u8>>>, TransportError> {
        Ok(self.try_recv()?.map(|m| want(&m).then_some(m)))
    }
}

/// A way for nodes to talk: creates publishers and subscribers by topic.
pub trait Transport: Send + Sync {
    /// Backend name (`local`, `iceoryx2`, `ros2`).
    fn name(&self) -> &'static str;
    fn publisher(&self, topic: &Topic) -> Result<Box<dyn RawPublisher>, TransportError>;
    fn subscriber(&self, topic: &Topic) -> Result<Box<dyn RawSubscriber>, TransportError>;
}

/// Refuses messages above [`MAX_MESSAGE_BYTES`] (every backend calls this).
pub fn check_size(topic: &str, bytes: &[u8]) -> Result<(), TransportError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(TransportError::TooLarge {
            topic: topic.to_string(),
            size: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    Ok(())
}

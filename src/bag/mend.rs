//! Making whole the bags a killed recorder left without their end: its
//! readable messages into a complete file under the bag's own name, the
//! original kept beside it as `<name>.mcap.truncated` (nothing is
//! deleted). A respawned recorder does it before it records on, the
//! launcher when the recorder is gone for good, so stock readers (`mcap`,
//! `rosbags`, `ros2 bag info`) read every message written before the kill.

use super::{is_complete, recover, BagError, Recovered};
use std::fmt;
use std::path::{Path, PathBuf};

/// What became of one incomplete bag.
#[derive(Debug)]
pub enum Mended {
    /// Made whole; the original is at `kept`.
    Recovered {
        bag: PathBuf,
        kept: PathBuf,
        r: Recovered,
    },
    /// Left as it is: its `.truncated` name is taken or it could not be
    /// renamed.
    NotSetAside { bag: PathBuf },
    /// Set aside at `kept`, but nothing could be recovered from it.
    Failed { kept: PathBuf, e: BagError },
}

impl fmt::Display for Mended {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Mended::Recovered { bag, kept, r } => write!(
                f,
                "recovered {}: {} messages on {} topics from the killed recorder's file (kept as {})",
                bag.display(),
                r.messages,
                r.topics,
                kept.display()
            ),
            Mended::NotSetAside { bag } => {
                write!(f, "{} is incomplete and could not be set aside", bag.display())
            }
            Mended::Failed { kept, e } => write!(f, "could not recover {}: {e}", kept.display()),
        }
    }
}

/// Every incomplete bag among `bags` made whole (complete ones and files
/// that do not exist are left alone).
pub fn make_whole(bags: &[PathBuf]) -> Vec<Mended> {
    let mut out = Vec::new();
    for bag in bags {
        if !bag.exists() || ends_with_magic(bag) || is_complete(bag).unwrap_or(true) {
            continue;
        }
        out.push(mend(bag));
    }
    out
}

/// Whether the file ends with MCAP's closing magic, as only a finished
/// writer leaves it (cheap: a finished run's bag is not read through).
fn ends_with_magic(bag: &Path) -> bool {
    use std::io::{Read, Seek, SeekFrom};
    const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
    let mut tail = [0u8; 8];
    std::fs::File::open(bag)
        .and_then(|mut f| {
            // (A file of the opening magic alone is no bag.)
            if f.metadata()?.len() <= 8 {
                return Err(std::io::ErrorKind::UnexpectedEof.into());
            }
            f.seek(SeekFrom::End(-8))?;
            f.read_exact(&mut tail)
        })
        .is_ok_and(|()| &tail == MAGIC)
}

fn mend(bag: &Path) -> Mended {
    let kept = bag.with_extension("mcap.truncated");
    if kept.exists() || std::fs::rename(bag, &kept).is_err() {
        return Mended::NotSetAside {
            bag: bag.to_path_buf(),
        };
    }
    match recover(&kept, bag) {
        Ok(r) => Mended::Recovered {
            bag: bag.to_path_buf(),
            kept,
            r,
        },
        Err(e) => Mended::Failed { kept, e },
    }
}

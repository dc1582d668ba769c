//! Recording off the control thread: an [`EpisodeWriter`] on its own thread, fed one step at a
//! time through a bounded channel. The loop pays for a copy and a send; serialising and
//! compressing happen on the other core. Nothing is dropped: when the writer falls `capacity`
//! steps behind, `send` waits.

use std::io::{Seek, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{SyncSender, sync_channel};
use std::thread::JoinHandle;

use pbvs_core::{EstimateError, Observation, PbvsState, PoseEstimate, Timestamp, Twist};

use crate::{DatasetError, EpisodeWriter};

/// What one control step writes: the image, the estimate or its error, the twist, the states.
#[derive(Clone, Debug)]
pub struct StepMessages {
    /// The command instant: the time of the estimate, the twist and the states (the observation
    /// and the image carry their own exposure stamps).
    pub stamp: Timestamp,
    /// The image's LED points (with ground truth, when known); `None` for a step that acted on
    /// the previous step's image again (it is in the log once).
    pub observation: Option<Observation>,
    /// The (filtered) estimate the controller acted on.
    pub estimate: Option<PoseEstimate>,
    /// The estimator's error, if it failed.
    pub error: Option<EstimateError>,
    /// The commanded twist.
    pub twist: Twist,
    /// The true `X`, when the plant knows it.
    pub true_state: Option<PbvsState>,
    /// The estimated `X`.
    pub estimated_state: Option<PbvsState>,
    /// The camera image the points came from (an image sensor), written PNG-compressed.
    pub image: Option<(Timestamp, crate::image::DecodedImage)>,
}

/// An [`EpisodeWriter`] running on its own thread.
pub struct BackgroundWriter {
    tx: Option<SyncSender<StepMessages>>,
    handle: Option<JoinHandle<Result<(), DatasetError>>>,
    backlog: Arc<AtomicUsize>,
}

impl BackgroundWriter {
    /// Moves `writer` to a new thread that writes each step it receives (estimates named
    /// `estimator`), at most `capacity` steps behind the sender.
    ///
    /// # Errors
    /// The thread cannot be spawned.
    pub fn spawn<W: Write + Seek + Send + 'static>(
        writer: EpisodeWriter<W>,
        estimator: String,
        capacity: usize,
    ) -> Result<Self, DatasetError> {
        Self::spawn_with(writer, estimator, capacity, |_| Ok(()))
    }

    /// As [`BackgroundWriter::spawn`], handing the sink to `complete` once the log is finished
    /// (a [`crate::CrashSafeFile`]'s `complete`).
    ///
    /// # Errors
    /// The thread cannot be spawned.
    pub fn spawn_with<W: Write + Seek + Send + 'static>(
        mut writer: EpisodeWriter<W>,
        estimator: String,
        capacity: usize,
        complete: impl FnOnce(W) -> Result<(), DatasetError> + Send + 'static,
    ) -> Result<Self, DatasetError> {
        let (tx, rx) = sync_channel::<StepMessages>(capacity.max(1));
        let backlog = Arc::new(AtomicUsize::new(0));
        let pending = Arc::clone(&backlog);
        let handle = std::thread::Builder::new().name("pbvs-recorder".into()).spawn(move || {
            for s in rx {
                pending.fetch_sub(1, Ordering::Relaxed);
                if let Some((stamp, image)) = &s.image {
                    writer.write_image(*stamp, image)?;
                }
                if let Some(o) = &s.observation {
                    writer.write_observation(o)?;
                }
                writer.write_estimate(s.stamp, &estimator, s.estimate.as_ref(), s.error.as_ref())?;
                writer.write_twist(s.stamp, &s.twist)?;
                if let Some(t) = &s.true_state {
                    writer.write_state(s.stamp, t, false)?;
                }
                if let Some(e) = &s.estimated_state {
                    writer.write_state(s.stamp, e, true)?;
                }
            }
            complete(writer.finish_into()?)
        })?;
        Ok(Self { tx: Some(tx), handle: Some(handle), backlog })
    }

    /// Queues one step (waits while the writer is `capacity` steps behind).
    ///
    /// # Errors
    /// The writer thread has stopped on an error; [`BackgroundWriter::finish`] returns it.
    pub fn send(&self, step: StepMessages) -> Result<(), DatasetError> {
        let tx = self.tx.as_ref().expect("present until finish");
        self.backlog.fetch_add(1, Ordering::Relaxed);
        tx.send(step).map_err(|_| {
            self.backlog.fetch_sub(1, Ordering::Relaxed);
            DatasetError::Io(std::io::Error::other("the recorder thread stopped on an error"))
        })
    }

    /// Steps queued and not yet taken by the writer.
    #[must_use]
    pub fn backlog(&self) -> usize {
        self.backlog.load(Ordering::Relaxed)
    }

    /// Writes what is queued, the summary and the end magic, and joins the thread.
    ///
    /// # Errors
    /// The writer's first error.
    pub fn finish(mut self) -> Result<(), DatasetError> {
        self.close()
    }

    fn close(&mut self) -> Result<(), DatasetError> {
        drop(self.tx.take());
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(DatasetError::Io(std::io::Error::other("the recorder thread panicked"))),
            None => Ok(()),
        }
    }
}

impl Drop for BackgroundWriter {
    /// Finishes the log if [`BackgroundWriter::finish`] was not called (errors are lost then).
    fn drop(&mut self) {
        let _ = self.close();
    }
}

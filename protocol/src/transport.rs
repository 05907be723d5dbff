//! Thin typed wrappers over iceoryx2: a process's node and wake-up listener, and senders and
//! receivers for fixed messages and for slices with a header.
//!
//! A sender publishes, then notifies the wake-up event service of every receiving process; a
//! receiver process blocks in [`Transport::wait`] (no busy spinning) and then polls its
//! subscribers. Ports are created with the sizes of [`Channel::sizes`].

use crate::error::ProtocolError;
use crate::services::{wake, Channel, Process, RunId};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use std::cell::RefCell;
use std::fmt::Debug;
use std::mem::MaybeUninit;
use std::rc::Rc;
use std::time::{Duration, Instant};

/// Longest sleep between liveness checks while waiting for a message. Messages themselves wake
/// the waiter at once; the tick only bounds how late a dead process is noticed.
pub const WAIT_TICK: Duration = Duration::from_millis(50);

/// Applies a channel's fixed sizes to a publish-subscribe service builder.
macro_rules! sized {
    ($builder:expr, $channel:expr) => {{
        let sizes = $channel.sizes();
        $builder
            .max_publishers(sizes.max_publishers)
            .max_subscribers(sizes.max_subscribers)
            .subscriber_max_buffer_size(sizes.subscriber_buffer)
            .subscriber_max_borrowed_samples(sizes.subscriber_borrowed)
            .history_size(0)
            .max_nodes(sizes.max_nodes)
            .enable_safe_overflow(true)
    }};
}

/// The iceoryx2 service variant used for every channel.
pub type Ipc = ipc::Service;

/// One process's connection to the run: its node and its wake-up listener.
pub struct Transport {
    run: RunId,
    me: Process,
    node: Node<Ipc>,
    listener: Listener<Ipc>,
    _wake: event::PortFactory<Ipc>,
    // One notifier per target process, shared by all senders (notifier ports are limited).
    wakers: RefCell<Vec<(Process, Rc<Waker>)>>,
}

/// A notifier on another process's wake-up service.
struct Waker {
    notifier: Notifier<Ipc>,
    _service: event::PortFactory<Ipc>,
}

impl Transport {
    /// Creates the node of process `me` in run `run` and its wake-up listener.
    ///
    /// `handle_signals`: let iceoryx2 turn SIGINT/SIGTERM into [`ProtocolError::Interrupted`]
    /// at the next wait instead of killing the process.
    pub fn new(run: &RunId, me: Process, handle_signals: bool) -> Result<Self, ProtocolError> {
        let config = run.iceoryx_config()?;
        let node_name =
            NodeName::new(me.name()).map_err(|e| ProtocolError::transport("node name", e))?;
        let mode = if handle_signals {
            SignalHandlingMode::HandleTerminationRequests
        } else {
            SignalHandlingMode::Disabled
        };
        let node = NodeBuilder::new()
            .config(&config)
            .name(&node_name)
            .signal_handling_mode(mode)
            .create::<Ipc>()
            .map_err(|e| ProtocolError::transport(format!("node of {}", me.name()), e))?;
        let wake = open_wake(&node, run, me)?;
        let listener = wake.listener_builder().create().map_err(|e| {
            ProtocolError::transport(format!("wake-up listener of {}", me.name()), e)
        })?;
        Ok(Self {
            run: run.clone(),
            me,
            node,
            listener,
            _wake: wake,
            wakers: RefCell::new(Vec::new()),
        })
    }

    /// The run this transport belongs to.
    pub fn run(&self) -> &RunId {
        &self.run
    }

    /// The iceoryx2 node (for node listing).
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// Removes the ports and shared memory of nodes whose process died (best effort: a node
    /// that cannot be cleaned up now is left to the next node creation).
    pub fn cleanup_dead_nodes(&self) {
        self.node.try_cleanup_dead_nodes();
    }

    /// The iceoryx2 version of this process, as iceoryx2 records it in every service it
    /// creates (and checks when another process opens one), read back from this process's
    /// wake-up service: the library's own number, never a second copy of it.
    pub fn iceoryx2_version(&self) -> Result<String, ProtocolError> {
        use iceoryx2::service::Service as _;
        let what = "details of the wake-up service";
        let config = self.run.iceoryx_config()?;
        let name = self.run.wake_name(self.me)?;
        Ipc::details(&name, &config, MessagingPattern::Event)
            .map_err(|e| ProtocolError::transport(what, e))?
            .map(|details| details.static_details.iceoryx2_version().to_string())
            .ok_or_else(|| ProtocolError::transport(what, "the service does not exist"))
    }

    /// Blocks until another process notifies us or `timeout` passes. Returns whether a
    /// notification arrived. A termination signal gives [`ProtocolError::Interrupted`].
    pub fn wait(&self, timeout: Duration) -> Result<bool, ProtocolError> {
        self.check_signals()?;
        let mut woke = false;
        let waited = self.listener.timed_wait(|_| woke = true, timeout);
        // A signal (SIGINT, or SIGCHLD from a child that ended) interrupts the wait: a
        // termination request is reported, anything else is just an early wake-up.
        self.check_signals()?;
        match waited {
            Ok(_) => Ok(woke),
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(true),
            Err(e) => Err(ProtocolError::transport("wake-up wait", e)),
        }
    }

    /// Waits, without spinning, until `poll` yields a value. Between polls it checks `alive`
    /// (which reports a dead peer or parent) and sleeps on the wake-up listener for at most
    /// [`WAIT_TICK`]. Gives [`ProtocolError::Timeout`] naming `what` after `timeout`.
    pub fn wait_for<R>(
        &self,
        what: &dyn Fn() -> String,
        timeout: Duration,
        mut poll: impl FnMut() -> Result<Option<R>, ProtocolError>,
        mut alive: impl FnMut() -> Result<(), ProtocolError>,
    ) -> Result<R, ProtocolError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(value) = poll()? {
                return Ok(value);
            }
            alive()?;
            let now = Instant::now();
            if now >= deadline {
                return Err(ProtocolError::Timeout {
                    waiting_for: what(),
                    after: timeout,
                });
            }
            self.wait((deadline - now).min(WAIT_TICK))?;
        }
    }

    /// [`ProtocolError::Interrupted`] once SIGINT or SIGTERM was received.
    pub fn check_signals(&self) -> Result<(), ProtocolError> {
        match self.node.wait(Duration::ZERO) {
            Ok(()) => Ok(()),
            Err(_) => Err(ProtocolError::Interrupted),
        }
    }

    fn wakers(&self, to: &[Process]) -> Result<Vec<Rc<Waker>>, ProtocolError> {
        let mut cache = self.wakers.borrow_mut();
        let mut out = Vec::with_capacity(to.len());
        for &p in to {
            if let Some((_, w)) = cache.iter().find(|(q, _)| *q == p) {
                out.push(Rc::clone(w));
                continue;
            }
            let service = open_wake(&self.node, &self.run, p)?;
            let notifier = service.notifier_builder().create().map_err(|e| {
                ProtocolError::transport(format!("notifier {} -> {}", self.me.name(), p.name()), e)
            })?;
            let waker = Rc::new(Waker {
                notifier,
                _service: service,
            });
            cache.push((p, Rc::clone(&waker)));
            out.push(waker);
        }
        Ok(out)
    }

    fn service_builder(
        &self,
        channel: Channel,
    ) -> Result<iceoryx2::service::builder::Builder<Ipc>, ProtocolError> {
        Ok(self.node.service_builder(&self.run.service_name(channel)?))
    }

    fn fixed_service<T: Debug + ZeroCopySend + 'static>(
        &self,
        channel: Channel,
    ) -> Result<publish_subscribe::PortFactory<Ipc, T, ()>, ProtocolError> {
        sized!(
            self.service_builder(channel)?.publish_subscribe::<T>(),
            channel
        )
        .open_or_create()
        .map_err(|e| ProtocolError::transport(format!("service {}", channel.name()), e))
    }

    fn slice_service<T: Debug + ZeroCopySend + 'static, H: Debug + ZeroCopySend + 'static>(
        &self,
        channel: Channel,
    ) -> Result<publish_subscribe::PortFactory<Ipc, [T], H>, ProtocolError> {
        sized!(
            self.service_builder(channel)?
                .publish_subscribe::<[T]>()
                .user_header::<H>(),
            channel
        )
        .open_or_create()
        .map_err(|e| ProtocolError::transport(format!("service {}", channel.name()), e))
    }

    /// A sender of fixed-size messages on `channel` that wakes the processes in `to`.
    pub fn message_sender<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        channel: Channel,
        to: &[Process],
    ) -> Result<MessageSender<T>, ProtocolError> {
        let service = self.fixed_service::<T>(channel)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(channel.sizes().publisher_loans)
            .create()
            .map_err(|e| ProtocolError::transport(format!("publisher {}", channel.name()), e))?;
        Ok(MessageSender {
            channel,
            publisher,
            wakers: self.wakers(to)?,
            _service: service,
        })
    }

    /// A receiver of fixed-size messages on `channel`.
    pub fn message_receiver<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        channel: Channel,
    ) -> Result<MessageReceiver<T>, ProtocolError> {
        let service = self.fixed_service::<T>(channel)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(channel.sizes().subscriber_buffer)
            .create()
            .map_err(|e| ProtocolError::transport(format!("subscriber {}", channel.name()), e))?;
        Ok(MessageReceiver {
            channel,
            subscriber,
            _service: service,
        })
    }

    /// A sender of `[T]` slices of up to `max_len` elements with header `H` on `channel`.
    pub fn slice_sender<
        T: Debug + Copy + ZeroCopySend + 'static,
        H: Debug + Default + ZeroCopySend + 'static,
    >(
        &self,
        channel: Channel,
        max_len: usize,
        to: &[Process],
    ) -> Result<SliceSender<T, H>, ProtocolError> {
        let service = self.slice_service::<T, H>(channel)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(max_len.max(1))
            .max_loaned_samples(channel.sizes().publisher_loans)
            .create()
            .map_err(|e| ProtocolError::transport(format!("publisher {}", channel.name()), e))?;
        Ok(SliceSender {
            channel,
            publisher,
            wakers: self.wakers(to)?,
            _service: service,
        })
    }

    /// A receiver of `[T]` slices with header `H` on `channel`.
    pub fn slice_receiver<
        T: Debug + Copy + ZeroCopySend + 'static,
        H: Debug + ZeroCopySend + 'static,
    >(
        &self,
        channel: Channel,
    ) -> Result<SliceReceiver<T, H>, ProtocolError> {
        let service = self.slice_service::<T, H>(channel)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(channel.sizes().subscriber_buffer)
            .create()
            .map_err(|e| ProtocolError::transport(format!("subscriber {}", channel.name()), e))?;
        Ok(SliceReceiver {
            channel,
            subscriber,
            _service: service,
        })
    }
}

fn open_wake(
    node: &Node<Ipc>,
    run: &RunId,
    owner: Process,
) -> Result<event::PortFactory<Ipc>, ProtocolError> {
    node.service_builder(&run.wake_name(owner)?)
        .event()
        .max_notifiers(wake::MAX_NOTIFIERS)
        .max_listeners(wake::MAX_LISTENERS)
        .max_nodes(wake::MAX_NODES)
        .event_id_max_value(wake::EVENT_ID_MAX)
        .open_or_create()
        .map_err(|e| ProtocolError::transport(format!("wake-up service of {}", owner.name()), e))
}

fn notify_all(wakers: &[Rc<Waker>], channel: Channel) -> Result<(), ProtocolError> {
    for w in wakers {
        w.notifier
            .notify()
            .map_err(|e| ProtocolError::transport(format!("notify after {}", channel.name()), e))?;
    }
    Ok(())
}

/// Publishes fixed-size messages and wakes their receivers.
pub struct MessageSender<T: Debug + Copy + ZeroCopySend + 'static> {
    channel: Channel,
    publisher: Publisher<Ipc, T, ()>,
    wakers: Vec<Rc<Waker>>,
    _service: publish_subscribe::PortFactory<Ipc, T, ()>,
}

impl<T: Debug + Copy + ZeroCopySend + 'static> MessageSender<T> {
    /// Sends one message.
    pub fn send(&self, value: T) -> Result<(), ProtocolError> {
        self.publisher
            .send_copy(value)
            .map_err(|e| ProtocolError::transport(format!("send on {}", self.channel.name()), e))?;
        notify_all(&self.wakers, self.channel)
    }
}

/// Receives fixed-size messages.
pub struct MessageReceiver<T: Debug + Copy + ZeroCopySend + 'static> {
    channel: Channel,
    subscriber: Subscriber<Ipc, T, ()>,
    _service: publish_subscribe::PortFactory<Ipc, T, ()>,
}

impl<T: Debug + Copy + ZeroCopySend + 'static> MessageReceiver<T> {
    /// The next queued message, if any.
    pub fn try_receive(&self) -> Result<Option<T>, ProtocolError> {
        let sample = self.subscriber.receive().map_err(|e| {
            ProtocolError::transport(format!("receive on {}", self.channel.name()), e)
        })?;
        Ok(sample.map(|s| *s.payload()))
    }
}

/// Publishes `[T]` slices with a header, written straight into shared memory.
pub struct SliceSender<
    T: Debug + Copy + ZeroCopySend + 'static,
    H: Debug + Default + ZeroCopySend + 'static,
> {
    channel: Channel,
    publisher: Publisher<Ipc, [T], H>,
    wakers: Vec<Rc<Waker>>,
    _service: publish_subscribe::PortFactory<Ipc, [T], H>,
}

impl<T: Debug + Copy + ZeroCopySend + 'static, H: Debug + Default + ZeroCopySend + 'static>
    SliceSender<T, H>
{
    /// Loans `len` elements, writes element `i` as `value(i)` in place (no buffer in between),
    /// sends, and wakes the receivers. Every element is written before the sample can be sent,
    /// so no stale shared memory is ever published.
    pub fn send_from_fn(
        &self,
        len: usize,
        header: H,
        value: impl FnMut(usize) -> T,
    ) -> Result<(), ProtocolError> {
        let mut sample = self.loan(len)?;
        *sample.user_header_mut() = header;
        self.publish(sample.write_from_fn(value))
    }

    /// Copies `values` into a loaned sample (one `memcpy`), sends it and wakes the receivers.
    pub fn send_slice(&self, header: H, values: &[T]) -> Result<(), ProtocolError> {
        let mut sample = self.loan(values.len())?;
        *sample.user_header_mut() = header;
        self.publish(sample.write_from_slice(values))
    }

    fn loan(&self, len: usize) -> Result<SampleMutUninit<Ipc, [MaybeUninit<T>], H>, ProtocolError> {
        self.publisher.loan_slice_uninit(len).map_err(|e| {
            ProtocolError::transport(format!("loan {len} values on {}", self.channel.name()), e)
        })
    }

    fn publish(&self, sample: SampleMut<Ipc, [T], H>) -> Result<(), ProtocolError> {
        sample
            .send()
            .map_err(|e| ProtocolError::transport(format!("send on {}", self.channel.name()), e))?;
        notify_all(&self.wakers, self.channel)
    }
}

/// Receives `[T]` slices with a header; samples are read in place (zero copy).
pub struct SliceReceiver<
    T: Debug + Copy + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
> {
    channel: Channel,
    subscriber: Subscriber<Ipc, [T], H>,
    _service: publish_subscribe::PortFactory<Ipc, [T], H>,
}

/// A received slice sample; dropping it returns the memory to the publisher.
pub type SliceSample<T, H> = Sample<Ipc, [T], H>;

impl<T: Debug + Copy + ZeroCopySend + 'static, H: Debug + ZeroCopySend + 'static>
    SliceReceiver<T, H>
{
    /// The next queued sample, if any.
    pub fn try_receive(&self) -> Result<Option<SliceSample<T, H>>, ProtocolError> {
        self.subscriber
            .receive()
            .map_err(|e| ProtocolError::transport(format!("receive on {}", self.channel.name()), e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The version of `name` that Cargo.lock resolved.
    fn locked_version(name: &str) -> String {
        let lock = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.lock"))
            .expect("Cargo.lock of the workspace");
        let entry = format!("name = \"{name}\"\nversion = \"");
        let start = lock.find(&entry).expect("package in Cargo.lock") + entry.len();
        lock[start..]
            .split('"')
            .next()
            .expect("version")
            .to_string()
    }

    #[test]
    fn the_iceoryx2_version_comes_from_the_library_and_matches_cargo_lock() {
        let run = RunId::new(&format!("version-{}", std::process::id())).expect("run id");
        let transport = Transport::new(&run, Process::Orchestrator, false).expect("transport");
        let version = transport.iceoryx2_version().expect("version");
        drop(transport);
        crate::resources::remove_leftovers(&run);
        assert_eq!(version, locked_version("iceoryx2"));
        assert!(crate::resources::leftovers(&run).is_empty());
    }
}

//! The advisor service: publishes a frozen trainer Q-table once into shared memory, where every
//! worker of an experiment reads it in place. It runs inside the sweep coordinator by default, or
//! as a standalone `irlab advisor` process.

use crate::ipc::{self, Ipc, TrainerService};
use crate::trainer::Trainer;
use anyhow::anyhow;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use irlab_schemas::ipc::TrainerHeader;

/// A published trainer table. The publisher owns the shared memory: keep this alive while
/// workers read the table.
pub struct TrainerPublisher {
    _service: TrainerService,
    publisher: Publisher<Ipc, [f32], TrainerHeader>,
    pub checksum: u32,
}

/// Who serves a trainer table for an experiment.
pub enum Publication {
    /// This process publishes it.
    Own(TrainerPublisher),
    /// Another process (a standalone advisor) already does.
    Elsewhere,
}

impl TrainerPublisher {
    /// Publishes `trainer` unless another process already publishes the same table.
    pub fn publish(node: &Node<Ipc>, trainer: &Trainer) -> anyhow::Result<Publication> {
        let checksum = trainer.checksum();
        let service = ipc::trainer_service(node, checksum)?;
        if service.dynamic_config().number_of_publishers() > 0 {
            return Ok(Publication::Elsewhere);
        }
        let q = trainer.q();
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(q.len())
            .allocation_strategy(AllocationStrategy::Static)
            // One sample in use plus one spare, however many workers subscribe.
            .override_sample_preallocation(|_| 2)
            .create()
            .map_err(|e| anyhow!("cannot publish the trainer table {checksum:08x}: {e:?}"))?;
        let mut sample = publisher
            .loan_slice_uninit(q.len())
            .map_err(|e| anyhow!("cannot loan shared memory for the trainer table: {e:?}"))?;
        *sample.user_header_mut() = TrainerHeader {
            checksum,
            states: crate::task::REGULAR_STATES as u32,
            actions: crate::task::ACTIONS as u32,
            publisher: std::process::id(),
        };
        sample
            .write_from_slice(q)
            .send()
            .map_err(|e| anyhow!("cannot send the trainer table: {e:?}"))?;
        Ok(Publication::Own(TrainerPublisher {
            _service: service,
            publisher,
            checksum,
        }))
    }

    /// Delivers the table to subscribers that arrived since the last call.
    pub fn update_connections(&self) {
        let _ = self.publisher.update_connections();
    }
}

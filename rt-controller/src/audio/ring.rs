//! The lock-free hand-over from an audio callback to the control loop: a preallocated ring of
//! fixed-size [`AudioBlock`]s, split by [`block_ring`] into one [`BlockProducer`] (callback
//! side) and one [`BlockConsumer`] (loop side).
//!
//! The ring is a crossbeam `ArrayQueue` whose slots are allocated once; neither side allocates
//! or locks afterwards. When the loop falls behind and the ring is full, the *newest* block is
//! dropped and counted as an overrun, so what the loop sees stays contiguous up to the gap.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crossbeam::queue::ArrayQueue;

use super::TimedBlock;

/// Samples per block: 11.6 ms at 44.1 kHz, shorter than any control period the loop uses.
pub const BLOCK_CAPACITY: usize = 512;

/// Up to [`BLOCK_CAPACITY`] consecutive mono samples and the capture time of the first.
#[derive(Debug, Clone, Copy)]
pub struct AudioBlock {
    /// Controller-clock capture time of the first sample (ns).
    pub t_first_ns: u64,
    len: usize,
    samples: [f32; BLOCK_CAPACITY],
}

impl AudioBlock {
    /// An empty block whose first sample will have been captured at `t_first_ns`.
    pub fn new(t_first_ns: u64) -> Self {
        Self {
            t_first_ns,
            len: 0,
            samples: [0.0; BLOCK_CAPACITY],
        }
    }

    /// Appends a sample; false (and nothing stored) when the block is full.
    pub fn push(&mut self, sample: f32) -> bool {
        match self.samples.get_mut(self.len) {
            Some(slot) => {
                *slot = sample;
                self.len += 1;
                true
            }
            None => false,
        }
    }

    /// The stored samples.
    pub fn samples(&self) -> &[f32] {
        self.samples.get(..self.len).unwrap_or(&[])
    }

    /// Number of stored samples.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no sample is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True when no more samples fit.
    pub fn is_full(&self) -> bool {
        self.len == BLOCK_CAPACITY
    }

    /// The block as the [`super::AudioSource`] trait hands it out.
    pub fn as_timed(&self) -> TimedBlock<'_> {
        TimedBlock {
            t_first_ns: self.t_first_ns,
            samples: self.samples(),
        }
    }
}

/// A ring of `capacity_blocks` blocks (at least 1), split into its two ends.
pub fn block_ring(capacity_blocks: usize) -> (BlockProducer, BlockConsumer) {
    let queue = Arc::new(ArrayQueue::new(capacity_blocks.max(1)));
    let overruns = Arc::new(AtomicU64::new(0));
    (
        BlockProducer {
            queue: Arc::clone(&queue),
            overruns: Arc::clone(&overruns),
        },
        BlockConsumer { queue, overruns },
    )
}

/// The writing end (one per ring; it is not `Clone`).
#[derive(Debug)]
pub struct BlockProducer {
    queue: Arc<ArrayQueue<AudioBlock>>,
    overruns: Arc<AtomicU64>,
}

impl BlockProducer {
    /// Queues a block; when the ring is full the block is dropped, counted, and false returned.
    pub fn push(&self, block: AudioBlock) -> bool {
        match self.queue.push(block) {
            Ok(()) => true,
            Err(_) => {
                self.overruns.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }
}

/// The reading end (one per ring; it is not `Clone`).
#[derive(Debug)]
pub struct BlockConsumer {
    queue: Arc<ArrayQueue<AudioBlock>>,
    overruns: Arc<AtomicU64>,
}

impl BlockConsumer {
    /// The oldest queued block, if any.
    pub fn pop(&self) -> Option<AudioBlock> {
        self.queue.pop()
    }

    /// Blocks queued now.
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    /// True when nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// Blocks dropped so far because the ring was full.
    pub fn overruns(&self) -> u64 {
        self.overruns.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block_with(t_first_ns: u64, values: &[f32]) -> AudioBlock {
        let mut block = AudioBlock::new(t_first_ns);
        for &v in values {
            assert!(block.push(v));
        }
        block
    }

    #[test]
    fn block_holds_samples_up_to_its_capacity() {
        let mut sut = AudioBlock::new(7);
        assert!(sut.is_empty());
        for i in 0..BLOCK_CAPACITY {
            assert!(sut.push(i as f32));
        }
        assert!(sut.is_full());
        assert!(!sut.push(1.0));
        assert_eq!(sut.len(), BLOCK_CAPACITY);
        assert_eq!(
            sut.samples()[BLOCK_CAPACITY - 1],
            (BLOCK_CAPACITY - 1) as f32
        );
        assert_eq!(sut.as_timed().t_first_ns, 7);
    }

    #[test]
    fn blocks_come_out_in_the_order_they_went_in() {
        let (producer, sut) = block_ring(4);
        assert!(producer.push(block_with(1, &[0.1])));
        assert!(producer.push(block_with(2, &[0.2, 0.3])));
        assert_eq!(sut.len(), 2);
        assert_eq!(sut.pop().unwrap().samples(), &[0.1]);
        let second = sut.pop().unwrap();
        assert_eq!(
            (second.t_first_ns, second.samples()),
            (2, &[0.2f32, 0.3][..])
        );
        assert!(sut.pop().is_none());
        assert!(sut.is_empty());
    }

    #[test]
    fn a_full_ring_drops_the_newest_block_and_counts_it() {
        let (producer, sut) = block_ring(2);
        assert!(producer.push(block_with(1, &[1.0])));
        assert!(producer.push(block_with(2, &[2.0])));
        assert!(!producer.push(block_with(3, &[3.0])));
        assert_eq!(sut.overruns(), 1);
        assert_eq!(sut.pop().unwrap().t_first_ns, 1);
        assert_eq!(sut.pop().unwrap().t_first_ns, 2);
    }

    #[test]
    fn a_zero_capacity_request_still_holds_one_block() {
        let (producer, sut) = block_ring(0);
        assert!(producer.push(AudioBlock::new(0)));
        assert!(!producer.push(AudioBlock::new(1)));
        assert_eq!(sut.overruns(), 1);
    }

    #[test]
    fn producer_and_consumer_work_across_threads() {
        let (producer, sut) = block_ring(8);
        let writer = std::thread::spawn(move || {
            let mut pushed = 0u64;
            while pushed < 1000 {
                if producer.push(block_with(pushed, &[pushed as f32])) {
                    pushed += 1;
                }
            }
        });
        let mut expected = 0u64;
        while expected < 1000 {
            if let Some(block) = sut.pop() {
                assert_eq!(block.t_first_ns, expected);
                expected += 1;
            }
        }
        writer.join().unwrap();
    }
}

//! Items in blocks: the records of items `64·b .. 64·b + 64` of one experiment share one sled
//! key (schema 6). sled's cost is per operation, not per byte (`examples/commit_speed.rs`), so
//! planning, committing and archiving a group of consecutive items takes one sled operation
//! per block instead of one per item.
//!
//! A block's value is its items' records back to back, in item order, each
//! `[u8 offset in the block][u32 length, little-endian][record]`; items not planned yet, or
//! already archived and dropped, are simply absent.

use crate::{Result, StoreError};

/// Items per block. Not tuned: a commit touching one item rewrites its whole block, so blocks
/// stay small, while a lease of thousands of items still spans few blocks; offsets fit in a
/// byte.
pub const ITEMS: u64 = 64;

pub fn of(item: u64) -> u64 {
    item / ITEMS
}

/// One block's records: (item number, encoded `ItemRecord`), in item order.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Block {
    pub first: u64,
    entries: Vec<(u64, Vec<u8>)>,
}

impl Block {
    pub fn empty(block: u64) -> Self {
        Self {
            first: block * ITEMS,
            entries: Vec::new(),
        }
    }

    pub fn decode(block: u64, raw: &[u8]) -> Result<Self> {
        if block > u64::MAX / ITEMS {
            return Err(Raw::new(block, raw).corrupt("no such block"));
        }
        let mut b = Self::empty(block);
        for entry in Raw::new(block, raw) {
            let (item, value) = entry?;
            b.entries.push((item, value.to_vec()));
        }
        Ok(b)
    }

    /// One item's record in an encoded block, read in place (a lookup copies nothing else).
    pub fn find(block: u64, raw: &[u8], item: u64) -> Result<Option<&[u8]>> {
        for entry in Raw::new(block, raw) {
            match entry? {
                (n, value) if n == item => return Ok(Some(value)),
                (n, _) if n > item => break,
                _ => {}
            }
        }
        Ok(None)
    }

    pub fn encode(&self) -> Vec<u8> {
        let size = self.entries.iter().map(|(_, v)| 5 + v.len()).sum();
        let mut out = Vec::with_capacity(size);
        for (item, v) in &self.entries {
            out.push((item - self.first) as u8);
            out.extend_from_slice(&(v.len() as u32).to_le_bytes());
            out.extend_from_slice(v);
        }
        out
    }

    pub fn get(&self, item: u64) -> Option<&[u8]> {
        self.position(item)
            .ok()
            .map(|i| self.entries[i].1.as_slice())
    }

    /// Sets an item's record; the item must be in this block.
    pub fn set(&mut self, item: u64, value: Vec<u8>) {
        debug_assert_eq!(of(item) * ITEMS, self.first);
        match self.position(item) {
            Ok(i) => self.entries[i].1 = value,
            Err(i) => self.entries.insert(i, (item, value)),
        }
    }

    pub fn into_entries(self) -> Vec<(u64, Vec<u8>)> {
        self.entries
    }

    /// The last item an encoded block holds, if any, read in place.
    pub fn last_in(block: u64, raw: &[u8]) -> Result<Option<u64>> {
        Raw::new(block, raw)
            .last()
            .transpose()
            .map(|last| last.map(|(n, _)| n))
    }

    fn position(&self, item: u64) -> std::result::Result<usize, usize> {
        self.entries.binary_search_by_key(&item, |(n, _)| *n)
    }
}

/// The entries of an encoded block, checked as they are read.
struct Raw<'a> {
    block: u64,
    rest: &'a [u8],
    last: Option<u64>,
}

impl<'a> Raw<'a> {
    fn new(block: u64, raw: &'a [u8]) -> Self {
        Self {
            block,
            rest: raw,
            last: None,
        }
    }

    fn corrupt(&mut self, message: &str) -> StoreError {
        self.rest = &[];
        StoreError::Corrupt {
            tree: "items",
            message: format!("block {}: {message}", self.block),
        }
    }
}

impl<'a> Iterator for Raw<'a> {
    type Item = Result<(u64, &'a [u8])>;

    fn next(&mut self) -> Option<Self::Item> {
        let rest = self.rest;
        let (&offset, tail) = rest.split_first()?;
        let Some(len) = tail.get(..4) else {
            return Some(Err(self.corrupt("truncated length")));
        };
        let len = u32::from_le_bytes(len.try_into().expect("4 bytes")) as usize;
        let Some(value) = tail.get(4..4 + len) else {
            return Some(Err(self.corrupt("truncated record")));
        };
        let Some(item) = self.block.checked_mul(ITEMS).map(|f| f + offset as u64) else {
            return Some(Err(self.corrupt("no such block")));
        };
        if u64::from(offset) >= ITEMS || self.last.is_some_and(|n| n >= item) {
            return Some(Err(self.corrupt("records out of order")));
        }
        self.last = Some(item);
        self.rest = &tail[4 + len..];
        Some(Ok((item, value)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_round_trip_and_keep_item_order() {
        let mut b = Block::empty(3);
        b.set(200, vec![1, 2, 3]);
        b.set(192, vec![]);
        b.set(255, vec![9; 300]);
        b.set(200, vec![4]);
        let raw = b.encode();
        // offset 0, empty; offset 8, [4]; offset 63, 300 bytes.
        assert_eq!(raw.len(), 5 + 6 + 305);
        assert_eq!(&raw[..5], &[0, 0, 0, 0, 0]);
        let back = Block::decode(3, &raw).unwrap();
        assert_eq!(back, b);
        assert_eq!(back.get(200), Some(&[4u8][..]));
        assert_eq!(back.get(201), None);
        assert_eq!(Block::find(3, &raw, 200).unwrap(), Some(&[4u8][..]));
        assert_eq!(
            Block::find(3, &raw, 255).unwrap().map(<[u8]>::len),
            Some(300)
        );
        assert_eq!(Block::find(3, &raw, 193).unwrap(), None);
        assert_eq!(Block::last_in(3, &raw).unwrap(), Some(255));
        assert_eq!(Block::last_in(3, &[]).unwrap(), None);
        let items: Vec<u64> = back.into_entries().iter().map(|(n, _)| *n).collect();
        assert_eq!(items, [192, 200, 255]);
    }

    #[test]
    fn damaged_blocks_are_corrupt_not_a_panic() {
        let mut b = Block::empty(0);
        b.set(1, vec![7; 10]);
        b.set(2, vec![7; 10]);
        let raw = b.encode();
        for cut in (1..raw.len()).filter(|c| *c != 15) {
            assert!(Block::decode(0, &raw[..cut]).is_err(), "cut at {cut}");
        }
        let mut swapped = raw.clone();
        swapped[0] = 2;
        swapped[15] = 1;
        assert!(Block::decode(0, &swapped).is_err());
        assert!(Block::decode(0, &[64, 0, 0, 0, 0]).is_err());
        assert!(Block::find(0, &raw[..20], 2).is_err());
        assert!(Block::last_in(0, &raw[..20]).is_err());
        // A block number no item has (a damaged key).
        assert!(Block::decode(u64::MAX, &raw).is_err());
        assert!(Block::find(u64::MAX, &raw, 3).is_err());
    }
}

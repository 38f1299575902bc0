//! Byte layouts of the store's keys: `<exp id> 0x00 [tag] <u64 big-endian>`, so that a prefix
//! scan returns one experiment's records in numeric order. Experiment ids never contain NUL.

pub const SCHEMA: &[u8] = b"schema";
/// In `meta`: the coordinator's secret ([`crate::Store::secret`]), a big-endian u64.
pub const SECRET: &[u8] = b"secret";
/// In `meta` while a store's items are being put in blocks (schema 5 to 6).
pub const ITEMS_INTO_BLOCKS: &[u8] = b"items-into-blocks";

pub fn exp_prefix(exp: &str) -> Vec<u8> {
    let mut k = Vec::with_capacity(exp.len() + 9);
    k.extend_from_slice(exp.as_bytes());
    k.push(0);
    k
}

/// The first key after every key of `exp`.
pub fn exp_end(exp: &str) -> Vec<u8> {
    let mut k = exp.as_bytes().to_vec();
    k.push(1);
    k
}

/// The key of a block of items (`block.rs`): `<exp id> 0x00 'B' <u64 big-endian>`. Schema 5's
/// one key per item had no 'B' (`is_item_key`).
pub fn item_block(exp: &str, block: u64) -> Vec<u8> {
    let mut k = exp_prefix(exp);
    k.push(b'B');
    k.extend_from_slice(&block.to_be_bytes());
    k
}

/// Whether an `items` key is schema 5's `<exp id> 0x00 <item u64>`, not a block's.
pub fn is_item_key(key: &[u8]) -> bool {
    key.len() >= 9 && key[key.len() - 9] == 0
}

/// The experiment id of a schema-5 item key ([`is_item_key`]).
pub fn exp_of_item_key(key: &[u8]) -> Option<&str> {
    std::str::from_utf8(&key[..key.len().checked_sub(9)?]).ok()
}

pub fn model_prefix(exp: &str, model: &str) -> Vec<u8> {
    let mut k = exp_prefix(exp);
    k.extend_from_slice(model.as_bytes());
    k.push(0);
    k
}

pub fn model(exp: &str, model: &str, version: u64) -> Vec<u8> {
    let mut k = model_prefix(exp, model);
    k.extend_from_slice(&version.to_be_bytes());
    k
}

pub fn suffix_u64(key: &[u8]) -> u64 {
    let mut b = [0u8; 8];
    if key.len() >= 8 {
        b.copy_from_slice(&key[key.len() - 8..]);
    }
    u64::from_be_bytes(b)
}

/// The model name in a [`model`] key of `exp`.
pub fn model_name(exp: &str, key: &[u8]) -> Option<String> {
    let rest = key.strip_prefix(exp_prefix(exp).as_slice())?;
    let name = rest.get(..rest.len().checked_sub(9)?)?;
    (rest.get(rest.len() - 9) == Some(&0))
        .then(|| String::from_utf8(name.to_vec()).ok())
        .flatten()
}

//! The packet's CRC-16: polynomial 0x8005, initial value 0, no reflection, no final XOR
//! (CRC-16/BUYPASS), over every byte from the header to the last parameter, after stuffing.
//! The lookup table is the one in ROBOTIS' protocol documentation, generated here from the
//! polynomial.

/// The 256-entry table (`TABLE[1] = 0x8005`, `TABLE[2] = 0x800F`, …).
pub const TABLE: [u16; 256] = table();

const fn table() -> [u16; 256] {
    let mut t = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
            bit += 1;
        }
        t[i] = crc;
        i += 1;
    }
    t
}

/// The CRC of `bytes`, continuing from `crc` (0 for a packet).
pub fn update(mut crc: u16, bytes: &[u8]) -> u16 {
    for &b in bytes {
        let i = ((crc >> 8) as u8 ^ b) as usize;
        crc = (crc << 8) ^ TABLE[i];
    }
    crc
}

/// The CRC of a whole packet body (header to last parameter).
pub fn crc16(bytes: &[u8]) -> u16 {
    update(0, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit by bit, the definition itself.
    fn bitwise(bytes: &[u8]) -> u16 {
        let mut crc = 0u16;
        for &b in bytes {
            crc ^= u16::from(b) << 8;
            for _ in 0..8 {
                crc = if crc & 0x8000 != 0 {
                    (crc << 1) ^ 0x8005
                } else {
                    crc << 1
                };
            }
        }
        crc
    }

    #[test]
    fn the_table_starts_as_robotis_prints_it_and_agrees_with_the_definition() {
        assert_eq!(
            TABLE[..8],
            [0x0000, 0x8005, 0x800F, 0x000A, 0x801B, 0x001E, 0x0014, 0x8011]
        );
        assert_eq!(TABLE[255], 0x0202);
        // CRC-16/BUYPASS check value.
        assert_eq!(crc16(b"123456789"), 0xFEE8);
        let data: Vec<u8> = (0..=255u8).cycle().take(1000).collect();
        assert_eq!(crc16(&data), bitwise(&data));
    }
}

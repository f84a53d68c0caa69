//! Pcap files and link-layer frames down to UDP payloads.
//!
//! [`PcapSource`] reads a classic pcap file (`pcap-file`) and yields each packet's UDP
//! payload with its capture time; [`udp_payload`] is the pure part (Ethernet, 802.1Q
//! VLAN, Linux cooked capture or raw IPv4, then IPv4 and UDP).

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use pcap_file::pcap::PcapReader;

/// Why a captured frame is not a UDP datagram we can use.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NetError {
    /// Shorter than its headers say.
    #[error("frame truncated: {len} bytes, headers need {need}")]
    Truncated {
        /// Bytes captured.
        len: usize,
        /// Bytes the headers need.
        need: usize,
    },
    /// Not IPv4/UDP (ARP, IPv6, TCP, ...).
    #[error("not an IPv4 UDP datagram")]
    NotUdp,
    /// An IPv4 fragment (reassembly is not supported).
    #[error("IPv4 fragment (not reassembled)")]
    Fragment,
    /// A link type other than Ethernet, Linux cooked capture or raw IP.
    #[error("unsupported pcap link type {0}")]
    LinkType(u32),
}

/// Errors opening or reading a pcap file.
#[derive(Debug, thiserror::Error)]
pub enum PcapError {
    /// The file cannot be opened.
    #[error("cannot open '{path}'")]
    Open {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The global header is not a pcap header (pcapng is not supported).
    #[error("'{path}' is not a pcap file: {source}")]
    Header {
        /// The file.
        path: PathBuf,
        /// Why.
        source: pcap_file::PcapError,
    },
    /// A packet record is corrupt or truncated; reading stops there.
    #[error("'{path}': corrupt packet record after packet {packet}: {source}")]
    Record {
        /// The file.
        path: PathBuf,
        /// Packets read before it.
        packet: u64,
        /// Why.
        source: pcap_file::PcapError,
    },
}

/// A UDP datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Udp<'a> {
    /// Source port.
    pub src_port: u16,
    /// Destination port.
    pub dst_port: u16,
    /// The payload (clipped to the UDP length field).
    pub payload: &'a [u8],
}

fn need(frame: &[u8], n: usize) -> Result<(), NetError> {
    if frame.len() < n {
        Err(NetError::Truncated {
            len: frame.len(),
            need: n,
        })
    } else {
        Ok(())
    }
}

fn be16(b: &[u8], at: usize) -> u16 {
    u16::from_be_bytes([b[at], b[at + 1]])
}

/// The UDP payload of one captured frame with pcap link type `linktype`
/// (1 Ethernet, 113 Linux cooked, 101/228 raw IPv4).
pub fn udp_payload(linktype: u32, frame: &[u8]) -> Result<Udp<'_>, NetError> {
    let ip_start = match linktype {
        1 => {
            need(frame, 14)?;
            let mut ethertype = be16(frame, 12);
            let mut off = 14;
            // 802.1Q / 802.1ad tags.
            while ethertype == 0x8100 || ethertype == 0x88a8 {
                need(frame, off + 4)?;
                ethertype = be16(frame, off + 2);
                off += 4;
            }
            if ethertype != 0x0800 {
                return Err(NetError::NotUdp);
            }
            off
        }
        113 => {
            need(frame, 16)?;
            if be16(frame, 14) != 0x0800 {
                return Err(NetError::NotUdp);
            }
            16
        }
        101 | 228 => 0,
        other => return Err(NetError::LinkType(other)),
    };
    let ip = &frame[ip_start..];
    need(ip, 20)?;
    if ip[0] >> 4 != 4 {
        return Err(NetError::NotUdp);
    }
    let ihl = usize::from(ip[0] & 0x0f) * 4;
    if ihl < 20 {
        return Err(NetError::NotUdp);
    }
    need(ip, ihl + 8)?;
    if ip[9] != 17 {
        return Err(NetError::NotUdp);
    }
    let flags_frag = be16(ip, 6);
    if flags_frag & 0x3fff != 0 {
        // More-fragments bit or a nonzero offset.
        return Err(NetError::Fragment);
    }
    let udp = &ip[ihl..];
    let udp_len = usize::from(be16(udp, 4));
    if udp_len < 8 {
        return Err(NetError::NotUdp);
    }
    need(udp, udp_len)?;
    Ok(Udp {
        src_port: be16(udp, 0),
        dst_port: be16(udp, 2),
        payload: &udp[8..udp_len],
    })
}

/// One packet of a pcap file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CapturedPacket {
    /// Capture time, nanoseconds since the Unix epoch.
    pub stamp_ns: u64,
    /// The captured bytes of the link-layer frame.
    pub data: Vec<u8>,
}

/// Reads a pcap file packet by packet.
pub struct PcapSource {
    path: PathBuf,
    reader: PcapReader<BufReader<File>>,
    linktype: u32,
    packets: u64,
    failed: bool,
}

impl PcapSource {
    /// Opens `path`.
    pub fn open(path: &Path) -> Result<PcapSource, PcapError> {
        let file = File::open(path).map_err(|source| PcapError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let reader = PcapReader::new(BufReader::new(file)).map_err(|source| PcapError::Header {
            path: path.to_path_buf(),
            source,
        })?;
        let linktype = u32::from(reader.header().datalink);
        Ok(PcapSource {
            path: path.to_path_buf(),
            reader,
            linktype,
            packets: 0,
            failed: false,
        })
    }

    /// The pcap link type (1 = Ethernet).
    pub fn linktype(&self) -> u32 {
        self.linktype
    }

    /// The next packet, `None` at the end; after an `Err` (a corrupt record) the file
    /// cannot be resynchronised and the next call returns `None`.
    pub fn next_packet(&mut self) -> Option<Result<CapturedPacket, PcapError>> {
        if self.failed {
            return None;
        }
        match self.reader.next_packet()? {
            Ok(p) => {
                self.packets += 1;
                let stamp_ns = u64::try_from(p.timestamp.as_nanos()).unwrap_or(u64::MAX);
                Some(Ok(CapturedPacket {
                    stamp_ns,
                    data: p.data.into_owned(),
                }))
            }
            Err(source) => {
                self.failed = true;
                Some(Err(PcapError::Record {
                    path: self.path.clone(),
                    packet: self.packets,
                    source,
                }))
            }
        }
    }
}

/// The shared test-data folder `../shared/data/pcap` (relative to the workspace), or
/// `None` with a printed message when it is absent.
pub fn shared_pcap_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/pcap");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "skipping: {} is absent (real sensor captures)",
            dir.display()
        );
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eth_udp(payload: &[u8]) -> Vec<u8> {
        let mut f = vec![0u8; 14];
        f[12] = 0x08;
        let mut ip = vec![0u8; 20];
        ip[0] = 0x45;
        ip[9] = 17;
        let total = 20 + 8 + payload.len();
        ip[2..4].copy_from_slice(&(total as u16).to_be_bytes());
        f.extend_from_slice(&ip);
        let mut udp = vec![0u8; 8];
        udp[0..2].copy_from_slice(&2368u16.to_be_bytes());
        udp[2..4].copy_from_slice(&2368u16.to_be_bytes());
        udp[4..6].copy_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
        f.extend_from_slice(&udp);
        f.extend_from_slice(payload);
        f
    }

    #[test]
    fn ethernet_ipv4_udp_payload() {
        let f = eth_udp(&[1, 2, 3, 4]);
        let u = udp_payload(1, &f).expect("udp");
        assert_eq!(u.dst_port, 2368);
        assert_eq!(u.payload, &[1, 2, 3, 4]);
        // Ethernet padding after the datagram is not part of the payload.
        let mut padded = f.clone();
        padded.extend_from_slice(&[0; 10]);
        assert_eq!(udp_payload(1, &padded).expect("udp").payload.len(), 4);
    }

    #[test]
    fn truncated_fragmented_and_foreign_frames_are_errors() {
        let f = eth_udp(&[0; 100]);
        for cut in [0, 5, 13, 14, 30, 41, 100] {
            assert!(
                matches!(udp_payload(1, &f[..cut]), Err(NetError::Truncated { .. })),
                "cut {cut}"
            );
        }
        let mut frag = f.clone();
        frag[14 + 6] = 0x20; // more fragments
        assert_eq!(udp_payload(1, &frag), Err(NetError::Fragment));
        let mut tcp = f.clone();
        tcp[14 + 9] = 6;
        assert_eq!(udp_payload(1, &tcp), Err(NetError::NotUdp));
        let mut arp = f.clone();
        arp[12] = 0x08;
        arp[13] = 0x06;
        assert_eq!(udp_payload(1, &arp), Err(NetError::NotUdp));
        assert_eq!(udp_payload(147, &f), Err(NetError::LinkType(147)));
    }

    #[test]
    fn corrupt_pcap_files_are_errors_not_panics() {
        let dir = tempfile::tempdir().expect("tmp");
        let junk = dir.path().join("junk.pcap");
        std::fs::write(&junk, b"this is not a pcap file at all, just text").expect("write");
        assert!(matches!(
            PcapSource::open(&junk),
            Err(PcapError::Header { .. })
        ));
        assert!(matches!(
            PcapSource::open(&dir.path().join("missing.pcap")),
            Err(PcapError::Open { .. })
        ));
        let Some(shared) = shared_pcap_dir() else {
            return;
        };
        // A real capture cut in the middle of its third packet: two packets, then one
        // error, then the end.
        let bytes = std::fs::read(shared.join("velodyne_example.pcap")).expect("read");
        let cut = 24 + 2 * (16 + 1248) + 16 + 600;
        let truncated = dir.path().join("truncated.pcap");
        std::fs::write(&truncated, &bytes[..cut]).expect("write");
        let mut src = PcapSource::open(&truncated).expect("open");
        assert_eq!(src.linktype(), 1);
        let mut ok = 0;
        let mut errors = 0;
        while let Some(p) = src.next_packet() {
            match p {
                Ok(_) => ok += 1,
                Err(_) => errors += 1,
            }
        }
        assert_eq!((ok, errors), (2, 1));
        // A record whose length field is absurd.
        let mut bad = bytes.clone();
        bad[24 + 8..24 + 12].copy_from_slice(&u32::MAX.to_le_bytes());
        let badp = dir.path().join("badlen.pcap");
        std::fs::write(&badp, &bad).expect("write");
        let mut src = PcapSource::open(&badp).expect("open");
        assert!(matches!(
            src.next_packet(),
            Some(Err(PcapError::Record { .. }))
        ));
        assert!(src.next_packet().is_none());
    }
}

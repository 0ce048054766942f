use empower::bag::{read_bag, peek_header};
fn main() {
    let p = std::env::args().nth(1).unwrap();
    let (msgs, _) = read_bag(std::path::Path::new(&p)).unwrap();
    let mut v: Vec<(u64, String, u64)> = msgs.iter().filter_map(|m| peek_header(&m.data).map(|h| (h.stamp.nanos(), m.topic.clone(), h.seq))).collect();
    v.sort();
    let start = v.len() / 2;
    let t0 = v[start].0;
    for (t, topic, seq) in &v[start..start + 40] {
        println!("{:8.3} ms {topic} {seq}", (*t - t0) as f64 / 1e6);
    }
}

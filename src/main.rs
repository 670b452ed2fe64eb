fn main() {
    println!("bico");
}

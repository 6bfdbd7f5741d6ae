// Reads an aobench telemetry file with @mcap/core (the reader Foxglove uses) and prints,
// as JSON, its schemas, channels, message counts per topic, the first metrics message and
// the first command decoded from its protobuf schema the way Foxglove decodes it (protobufjs
// from the file's FileDescriptorSet).
// usage: node read_mcap.js FILE   (with @mcap/core, fzstd and protobufjs installed beside it)
const fs = require("fs");
const { McapIndexedReader } = require("@mcap/core");
const { decompress } = require("fzstd");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

async function main(path) {
  const fd = fs.openSync(path, "r");
  const size = BigInt(fs.fstatSync(fd).size);
  const readable = {
    size: async () => size,
    read: async (offset, length) => {
      const buf = Buffer.alloc(Number(length));
      fs.readSync(fd, buf, 0, Number(length), Number(offset));
      return new Uint8Array(buf.buffer, buf.byteOffset, buf.byteLength);
    },
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
  });
  const counts = {};
  let metrics = null;
  let command = null;
  const decoder = new TextDecoder();
  for await (const message of reader.readMessages()) {
    const topic = reader.channelsById.get(message.channelId).topic;
    counts[topic] = (counts[topic] || 0) + 1;
    if (topic === "/loop/metrics" && metrics === null) metrics = JSON.parse(decoder.decode(message.data));
    if (topic === "/dm/command" && command === null) {
      const schema = reader.schemasById.get(reader.channelsById.get(message.channelId).schemaId);
      const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
      const m = root.lookupType(schema.name).decode(message.data);
      command = { frame: Number(m.frame), unit: m.unit, shape: m.shape, data: Array.from(m.data) };
    }
  }
  const schemas = [...reader.schemasById.values()].map((s) => [s.name, s.encoding]);
  const channels = [...reader.channelsById.values()].map((c) => [c.topic, c.messageEncoding]);
  const metadata = [];
  for await (const m of reader.readMetadata()) metadata.push(m.name);
  console.log(JSON.stringify({ schemas, channels, counts, metrics, command, metadata }));
}

main(process.argv[2]).catch((e) => { console.error(String(e)); process.exit(1); });

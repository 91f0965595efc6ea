// Watches a hydrotwin session with Foxglove's own client (`@foxglove/ws-protocol`'s
// FoxgloveClient over the `ws` package), not hydrotwin's: subscribes to every channel it is
// advertised and prints what arrived, in validate_topics.py's --live form.
//
//     node foxglove_client.js NODE_MODULES ws://127.0.0.1:PORT/ws SECONDS
//
// Prints {"serverInfo", "channels", "messages": [{"channel", "timestamp_ns", "payload"}],
// "errors"} and exits 1 on a protocol error or when nothing arrived.
'use strict';

const path = require('path');
const [modules, url, seconds] = process.argv.slice(2);
const { FoxgloveClient } = require(path.join(modules, '@foxglove/ws-protocol'));
const WebSocket = require(path.join(modules, 'ws'));

const client = new FoxgloveClient({
  ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]),
});
const out = { serverInfo: null, channels: [], messages: [], errors: [] };
const channelOf = new Map(); // subscription id -> channel id
const decoder = new TextDecoder();

client.on('serverInfo', (info) => { out.serverInfo = info; });
client.on('advertise', (channels) => {
  for (const channel of channels) {
    out.channels.push(channel);
    channelOf.set(client.subscribe(channel.id), channel.id);
  }
});
client.on('message', ({ subscriptionId, timestamp, data }) => {
  const channel = channelOf.get(subscriptionId);
  try {
    const payload = JSON.parse(decoder.decode(data));
    out.messages.push({ channel, timestamp_ns: timestamp.toString(), payload });
  } catch (e) {
    out.errors.push(`channel ${channel}: ${e.message}`);
  }
});
client.on('error', (e) => out.errors.push(String(e?.message ?? e)));

setTimeout(() => {
  client.close();
  const code = out.errors.length === 0 && out.messages.length > 0 ? 0 : 1;
  // Exit once the pipe has taken all of it (a write to a pipe is asynchronous).
  process.stdout.write(JSON.stringify(out), () => process.exit(code));
}, Number(seconds) * 1000);

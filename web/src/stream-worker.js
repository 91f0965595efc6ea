// The session's foxglove.websocket.v1 connection, in a dedicated worker so that the page's
// main thread — busy rendering the twin and the plots — cannot delay the operator's deadman
// heartbeat. It subscribes to every advertised channel but those drawn for Foxglove's 3D
// panel (/tf, /scene: the twin poses its own model), calls services, follows parameters,
// reconnects with exponential backoff (0.5 s doubling to 8 s) and, while the page holds the
// lease, publishes /joystick/input every 40 ms.
//
// The heartbeat vouches only for input the page has read: the page posts its handle state
// every animation frame and every 40 ms; when the newest is older than 100 ms (the page is
// stalled, hidden or gone) the worker publishes the handle with the deadman released and
// the rates zero. The server then halts and holds (not latched: the deadman is the
// operator's own act), and drives on once the page reads its input again. A heartbeat that
// stops — the worker, the browser or the network gone — is the server's command timeout,
// latched until the operator enables again.
//
// Page → worker: {op: 'open', sessionId}, {op: 'input', input, publish}, {op: 'publishOnce',
// input}, {op: 'call', callId, name, request}, {op: 'getParameters'}, {op: 'setParameters',
// parameters}, {op: 'close'}.
// Worker → page: {type: 'state', state}, {type: 'services', names}, {type: 'message', topic,
// value, timeS},
// {type: 'status', level, message}, {type: 'parameters', values}, {type: 'answer', callId,
// value}, {type: 'failure', callId, message}.

const SUBPROTOCOL = 'foxglove.websocket.v1';
const JOYSTICK_TOPIC = '/joystick/input';
const BACKOFF_MIN_MS = 500;
const BACKOFF_MAX_MS = 8000;
/** Publish the operator's handle this often (the server's command timeout is 100 ms). */
const PUBLISH_MS = 40;
/** Page input older than this is not vouched for: published with the deadman released. */
const PAGE_INPUT_MAX_AGE_MS = 100;
const CALL_TIMEOUT_MS = 5000;
/** Topics for Foxglove's 3D panel, not read here. */
const FOR_FOXGLOVE = new Set(['/tf', '/scene']);
const decoder = new TextDecoder();
const encoder = new TextEncoder();

class Connection {
  constructor(sessionId) {
    this.sessionId = sessionId;
    this.channels = new Map(); // subscription id -> topic
    this.services = new Map(); // name -> id
    this.pending = new Set(); // call ids awaiting an answer
    this.backoffMs = BACKOFF_MIN_MS;
    this.closed = false;
    this.connected = false;
    this.joystickChannel = null;
    this.input = null; // {input, publish, atMs}
    this.heartbeat = setInterval(() => this.beat(), PUBLISH_MS);
    this.connect();
  }

  connect() {
    const scheme = location.protocol === 'https:' ? 'wss' : 'ws';
    const url = `${scheme}://${location.host}/ws?session=${encodeURIComponent(this.sessionId)}`;
    const ws = new WebSocket(url, [SUBPROTOCOL]);
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    ws.onopen = () => {
      this.connected = true;
      this.backoffMs = BACKOFF_MIN_MS;
      postMessage({ type: 'state', state: { connected: true } });
    };
    ws.onmessage = (event) => this.receive(event.data);
    ws.onclose = (event) => {
      const wasConnected = this.connected;
      this.connected = false;
      this.joystickChannel = null;
      this.services.clear();
      postMessage({ type: 'services', names: [] });
      for (const callId of this.pending) postMessage({ type: 'failure', callId, message: 'the connection closed' });
      this.pending.clear();
      if (this.closed) return;
      // Every drop is retried (a restarted server ends its sessions with 1001 too); the
      // backoff keeps a server that refuses or is gone from being hammered.
      const retryInMs = this.backoffMs;
      postMessage({ type: 'state', state: { connected: false, retryInMs, closeCode: event.code, reason: event.reason, wasConnected } });
      setTimeout(() => { if (!this.closed) this.connect(); }, this.backoffMs);
      this.backoffMs = Math.min(this.backoffMs * 2, BACKOFF_MAX_MS);
    };
  }

  close() {
    this.closed = true;
    clearInterval(this.heartbeat);
    this.ws?.close(1000);
  }

  receive(data) {
    if (typeof data === 'string') {
      let message;
      try { message = JSON.parse(data); } catch { return; }
      switch (message.op) {
        case 'serverInfo':
          // Messages are stamped in Unix time; the session's time 0 turns them back.
          this.startNs = /^\d+$/.test(message.metadata?.start_unix_ns ?? '') ? BigInt(message.metadata.start_unix_ns) : 0n;
          break;
        case 'advertise': {
          const subscriptions = [];
          for (const channel of message.channels) {
            this.channels.set(channel.id, channel.topic);
            if (!FOR_FOXGLOVE.has(channel.topic)) subscriptions.push({ id: channel.id, channelId: channel.id });
          }
          this.send({ op: 'subscribe', subscriptions });
          break;
        }
        case 'advertiseServices':
          for (const service of message.services) this.services.set(service.name, service.id);
          postMessage({ type: 'services', names: [...this.services.keys()] });
          break;
        case 'serviceCallFailure':
          if (this.pending.delete(message.callId)) postMessage({ type: 'failure', callId: message.callId, message: message.message });
          break;
        case 'status':
          postMessage({ type: 'status', level: message.level, message: message.message });
          break;
        case 'parameterValues':
          postMessage({ type: 'parameters', values: message.parameters });
          break;
        default:
          break;
      }
      return;
    }
    const view = new DataView(data);
    const opcode = view.getUint8(0);
    if (opcode === 1) {
      const topic = this.channels.get(view.getUint32(1, true));
      if (topic === undefined) return;
      let value;
      try { value = JSON.parse(decoder.decode(new Uint8Array(data, 13))); } catch { return; }
      // The message's timestamp is Unix time, ns: less the session's time 0, session time.
      const timeS = Number(view.getBigUint64(5, true) - (this.startNs ?? 0n)) / 1e9;
      postMessage({ type: 'message', topic, value, timeS });
    } else if (opcode === 3) {
      const callId = view.getUint32(5, true);
      const encodingLength = view.getUint32(9, true);
      if (!this.pending.delete(callId)) return;
      let value = null;
      try { value = JSON.parse(decoder.decode(new Uint8Array(data, 13 + encodingLength))); } catch { /* empty */ }
      postMessage({ type: 'answer', callId, value });
    }
  }

  send(message) {
    if (this.ws?.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(message));
  }

  call(callId, name, request) {
    const id = this.services.get(name);
    if (!this.connected || id === undefined) {
      postMessage({ type: 'failure', callId, message: `not connected (${name})` });
      return;
    }
    const body = encoder.encode(JSON.stringify(request));
    const encoding = encoder.encode('json');
    const frame = new Uint8Array(13 + encoding.length + body.length);
    const view = new DataView(frame.buffer);
    view.setUint8(0, 2);
    view.setUint32(1, id, true);
    view.setUint32(5, callId, true);
    view.setUint32(9, encoding.length, true);
    frame.set(encoding, 13);
    frame.set(body, 13 + encoding.length);
    this.pending.add(callId);
    this.ws.send(frame);
    setTimeout(() => {
      if (this.pending.delete(callId)) postMessage({ type: 'failure', callId, message: `${name}: no answer in 5 s` });
    }, CALL_TIMEOUT_MS);
  }

  /** The heartbeat: the page's newest input while it is fresh, else the deadman released. */
  beat() {
    if (!this.input?.publish) return;
    const { input, atMs } = this.input;
    if (performance.now() - atMs <= PAGE_INPUT_MAX_AGE_MS) {
      this.publish(input);
    } else {
      this.publish({ pose: input.pose, velocity: input.velocity.map(() => 0), deadman: false });
    }
  }

  /** Publishes one handle state on /joystick/input (advertised on first use). */
  publish(input) {
    if (!this.connected) return;
    if (this.joystickChannel === null) {
      this.joystickChannel = 1;
      this.send({ op: 'advertise', channels: [{ id: 1, topic: JOYSTICK_TOPIC, encoding: 'json', schemaName: 'hydrotwin/JoystickInput' }] });
    }
    const body = encoder.encode(JSON.stringify(input));
    const frame = new Uint8Array(5 + body.length);
    const view = new DataView(frame.buffer);
    view.setUint8(0, 1);
    view.setUint32(1, this.joystickChannel, true);
    frame.set(body, 5);
    this.ws.send(frame);
  }
}

let connection = null;

onmessage = ({ data }) => {
  if (data.op === 'open') {
    connection?.close();
    connection = new Connection(data.sessionId);
    return;
  }
  if (!connection) return;
  switch (data.op) {
    case 'input':
      connection.input = { input: data.input, publish: data.publish, atMs: performance.now() };
      break;
    case 'publishOnce':
      connection.publish(data.input);
      break;
    case 'call':
      connection.call(data.callId, data.name, data.request);
      break;
    case 'getParameters':
      connection.send({ op: 'getParameters', parameterNames: [], id: 'all' });
      connection.send({ op: 'subscribeParameterUpdates', parameterNames: [] });
      break;
    case 'setParameters':
      connection.send({ op: 'setParameters', parameters: data.parameters, id: 'set' });
      break;
    case 'close':
      connection.close();
      connection = null;
      close();
      break;
    default:
      break;
  }
};

// A Foxglove WebSocket protocol client for the tests of hyst_lab.live (tests/live/).
//
//   node client.js <mode> <config.json>
//
// It speaks the protocol with @foxglove/ws-protocol's FoxgloveClient over a `ws` WebSocket
// that offers the subprotocol foxglove.sdk.v1 (the only one foxglove-sdk 0.30 servers accept),
// decodes ros2msg/CDR channels with @foxglove/rosmsg + @foxglove/rosmsg2-serialization (what
// the Foxglove app uses) and JSON channels with JSON.parse, and runs the user scripts of a
// Foxglove layout (compiled with TypeScript in strict mode, as the app does) on the messages
// of their input topics. It prints JSON lines on stdout: {"event": "ready"} once it is
// subscribed, then {"event": "result", ...}.
//
// Modes (config fields in brackets):
//   collect     subscribe to every advertised channel, get the parameters, wait for a message
//               on [readyTopic], say ready, then collect (the messages of [keep], default all)
//               until [expect] (topic -> count; null: none) is met or [timeoutMs] passes;
//               with [layout], run its scripts on what arrives. Status messages, and the
//               messages of the topics in [stream], are also printed as they come.
//               [readyOnSubscribe]: ready as soon as it subscribed (for a server that waits
//               for its client before it has anything to send: hyst run --live-wait-client);
//               [untilClose]: the result when the server ends the connection.
//   stall       subscribe to everything, say ready, then never read again (socket paused)
//               from the first message on; says {"event": "stalled"}.
//   disconnect  subscribe to everything, say ready, drop the connection after
//               [disconnectAfter] messages.
//   scripts     no server: decode [messages] (base64 CDR of type [schemaName], definition
//               [schema]) and run the scripts of [layout] on them.
"use strict";

const fs = require("fs");
const vm = require("vm");

const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const ts = require("typescript");

const SUBPROTOCOL = "foxglove.sdk.v1";
const SCRIPT_PREFIX = "/studio_script/";
// The compiler options of Foxglove's user scripts: strict TypeScript, ES2022, CommonJS.
const COMPILER_OPTIONS = {
  strict: true,
  target: ts.ScriptTarget.ES2022,
  module: ts.ModuleKind.CommonJS,
  lib: ["lib.es2022.d.ts"],
  types: [],
};

function emit(event, then) {
  process.stdout.write(JSON.stringify(event, replacer) + "\n", then);
}

// Exit once what was written to stdout is out (a pipe is written asynchronously).
function emitAndExit(event) {
  emit(event, () => process.exit(0));
}

function replacer(_key, value) {
  if (typeof value === "bigint") {
    return value.toString();
  }
  if (ArrayBuffer.isView(value) && !(value instanceof DataView)) {
    return Array.from(value);
  }
  return value;
}

function fail(message) {
  process.stderr.write(`client.js: ${message}\n`);
  process.exit(2);
}

// -- user scripts ----------------------------------------------------------------------------

// Return the script's report (inputs, output, fields of its return type, diagnostics) and, if
// it compiled without a diagnostic, its default export.
function compileScript(id, name, sourceCode) {
  const fileName = `${SCRIPT_PREFIX}${id}.ts`;
  const host = ts.createCompilerHost(COMPILER_OPTIONS);
  const readSource = host.getSourceFile.bind(host);
  host.getSourceFile = (file, language) =>
    file === fileName ? ts.createSourceFile(file, sourceCode, language, true) : readSource(file, language);
  const program = ts.createProgram([fileName], COMPILER_OPTIONS, host);
  const diagnostics = ts
    .getPreEmitDiagnostics(program)
    .map((d) => ts.flattenDiagnosticMessageText(d.messageText, "\n"));
  const report = { id, name, inputs: [], output: null, fields: [], diagnostics };
  // The app reads the output topic with this pattern, and wants it under /studio_script/.
  const match = /^\s*export\s+const\s+output\s*=\s*("([^"]+)"|'([^']+)')/m.exec(sourceCode);
  report.output = match ? match[2] ?? match[3] : null;
  if (report.output === null || !report.output.startsWith(SCRIPT_PREFIX)) {
    diagnostics.push(`output must be a string literal starting with ${SCRIPT_PREFIX}`);
  }
  const source = program.getSourceFile(fileName);
  const checker = program.getTypeChecker();
  const moduleSymbol = checker.getSymbolAtLocation(source);
  const exported = moduleSymbol ? checker.getExportsOfModule(moduleSymbol) : [];
  const inputs = exported.find((s) => s.escapedName === "inputs");
  const declaration = inputs?.declarations?.[0];
  if (
    declaration &&
    ts.isVariableDeclaration(declaration) &&
    declaration.initializer &&
    ts.isArrayLiteralExpression(declaration.initializer) &&
    declaration.initializer.elements.every(ts.isStringLiteral)
  ) {
    report.inputs = declaration.initializer.elements.map((e) => e.text);
  } else {
    diagnostics.push("inputs must be an array of string literals");
  }
  report.fields = returnFields(checker, exported, diagnostics);
  if (diagnostics.length > 0) {
    return { report, run: null };
  }
  let js = "";
  program.emit(source, (file, text) => {
    if (file.endsWith(".js")) {
      js = text;
    }
  });
  const module = { exports: {} };
  vm.runInNewContext(js, { module, exports: module.exports }, { filename: `${name}.js` });
  if (typeof module.exports.default !== "function") {
    diagnostics.push("the default export is not a function");
    return { report, run: null };
  }
  return { report, run: module.exports.default };
}

// The app derives the output's datatype from the default export's return type: one object
// type (undefined allowed) of named properties. Here each must also be a number.
function returnFields(checker, exported, diagnostics) {
  const main = exported.find((s) => s.escapedName === "default");
  const declaration = main?.declarations?.[0];
  if (!declaration) {
    diagnostics.push("no default export");
    return [];
  }
  const signatures = checker.getTypeAtLocation(declaration).getCallSignatures();
  if (signatures.length !== 1) {
    diagnostics.push("the default export must be one function");
    return [];
  }
  const returned = checker.getReturnTypeOfSignature(signatures[0]).getNonNullableType();
  if (returned.isUnion() || returned.isIntersection()) {
    diagnostics.push("the return type must be one object type (or undefined)");
    return [];
  }
  const decl = returned.getSymbol()?.declarations?.[0];
  if (!decl || !(ts.isTypeLiteralNode(decl) || ts.isInterfaceDeclaration(decl))) {
    diagnostics.push("the return type must be a type literal or an interface");
    return [];
  }
  const fields = [];
  for (const member of decl.members) {
    if (!ts.isPropertySignature(member) || !member.type) {
      diagnostics.push(`return type member ${member.getText()} is not a typed property`);
    } else if (member.type.kind !== ts.SyntaxKind.NumberKeyword) {
      diagnostics.push(`return type field ${member.name.getText()} is not a number`);
    } else {
      fields.push(member.name.getText());
    }
  }
  return fields;
}

function loadScripts(layoutPath) {
  if (!layoutPath) {
    return [];
  }
  const layout = JSON.parse(fs.readFileSync(layoutPath, "utf8"));
  return Object.entries(layout.userNodes ?? {}).map(([id, node]) =>
    compileScript(id, node.name, node.sourceCode),
  );
}

function runScripts(scripts, outputs, topic, logTime, message) {
  for (const { report, run } of scripts) {
    if (run === null || !report.inputs.includes(topic)) {
      continue;
    }
    const receiveTime = { sec: Number(logTime / 1000000000n), nsec: Number(logTime % 1000000000n) };
    const result = run({ topic, receiveTime, message }, {});
    (outputs[report.output] ??= []).push({ logTime, message: result ?? null });
  }
}

// -- decoding --------------------------------------------------------------------------------

function decoderOf(channel) {
  if (channel.encoding === "cdr" && channel.schemaEncoding === "ros2msg") {
    const reader = new MessageReader(parse(channel.schema, { ros2: true }));
    return (data) => reader.readMessage(data);
  }
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (data) => JSON.parse(text.decode(data));
  }
  return null;
}

// -- modes -----------------------------------------------------------------------------------

function scriptsMode(config) {
  const scripts = loadScripts(config.layout);
  const reader = new MessageReader(parse(config.schema, { ros2: true }));
  const outputs = {};
  const inputs = [];
  config.messages.forEach((b64, i) => {
    const message = reader.readMessage(Buffer.from(b64, "base64"));
    inputs.push(message);
    runScripts(scripts, outputs, config.topic, BigInt(i), message);
  });
  emit({ event: "result", scripts: scripts.map((s) => s.report), inputs, outputs });
}

function connect(config) {
  const ws = new WebSocket(config.url, [SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  const state = {
    ws,
    client,
    serverInfo: null,
    protocol: null,
    channels: new Map(), // channel id -> channel
    subscriptions: new Map(), // subscription id -> { channel, decode }
    messages: {}, // topic -> [{ logTime, message }]
    counts: {},
    statuses: [],
    parameters: null,
    errors: [],
    ready: false,
    total: 0,
  };
  client.on("open", () => {
    state.protocol = ws.protocol;
  });
  client.on("error", (error) => state.errors.push(String(error?.message ?? error)));
  client.on("serverInfo", (info) => {
    state.serverInfo = info;
  });
  client.on("status", (status) => {
    state.statuses.push(status);
    emit({ event: "status", ...status });
  });
  client.on("advertise", (channels) => {
    for (const channel of channels) {
      state.channels.set(channel.id, channel);
      const decode = decoderOf(channel);
      if (decode === null) {
        state.errors.push(`cannot decode ${channel.topic}: ${channel.encoding}/${channel.schemaEncoding}`);
        continue;
      }
      const id = client.subscribe(channel.id);
      state.subscriptions.set(id, { channel, decode });
    }
    if (config.readyOnSubscribe && !state.ready) {
      // Subscribed (the server sends nothing on a channel before it has the subscription):
      // every message from now on counts; the parameters are asked for at once.
      state.ready = true;
      client.getParameters([], "all");
      emit({ event: "ready", protocol: state.protocol });
    }
  });
  client.on("parameterValues", (event) => {
    state.parameters = event.parameters;
    maybeReady(state, config);
  });
  return state;
}

function maybeReady(state, config) {
  if (!state.ready && state.parameters !== null && state.sawReadyTopic) {
    state.ready = true;
    emit({ event: "ready", protocol: state.protocol });
  }
}

function collectMode(config) {
  const scripts = loadScripts(config.layout);
  const state = connect(config);
  const outputs = {};
  let finished = false;
  const finish = (complete) => {
    if (finished) {
      return;
    }
    finished = true;
    state.client.close();
    emitAndExit({
      event: "result",
      complete,
      protocol: state.protocol,
      serverInfo: state.serverInfo,
      channels: [...state.channels.values()],
      parameters: state.parameters,
      statuses: state.statuses,
      errors: state.errors,
      counts: state.counts,
      messages: state.messages,
      scripts: scripts.map((s) => s.report),
      outputs,
    });
  };
  const timer = setTimeout(() => finish(false), config.timeoutMs);
  if (config.untilClose) {
    // The server ends the connection when its run ends: what came until then is the result.
    state.client.on("close", () => {
      clearTimeout(timer);
      finish(true);
    });
  }
  state.client.on("message", ({ subscriptionId, timestamp, data }) => {
    const sub = state.subscriptions.get(subscriptionId);
    if (sub === undefined) {
      return;
    }
    const topic = sub.channel.topic;
    let message;
    try {
      message = sub.decode(data);
    } catch (error) {
      state.errors.push(`${topic}: cannot decode: ${error}`);
      return;
    }
    if (topic === config.readyTopic && !state.sawReadyTopic) {
      state.sawReadyTopic = true;
      state.client.getParameters([], "all");
    }
    if (!state.ready || finished) {
      return;
    }
    state.counts[topic] = (state.counts[topic] ?? 0) + 1;
    if (config.keep === undefined || config.keep.includes(topic)) {
      (state.messages[topic] ??= []).push({ logTime: timestamp, message });
    }
    runScripts(scripts, outputs, topic, timestamp, message);
    if ((config.stream ?? []).includes(topic)) {
      emit({ event: "message", topic, logTime: timestamp, message });
    }
    const expect = config.expect ?? null;
    if (expect !== null && Object.entries(expect).every(([t, n]) => (state.counts[t] ?? 0) >= n)) {
      clearTimeout(timer);
      finish(true);
    }
  });
}

function stallMode(config) {
  const state = connect(config);
  state.client.on("message", ({ subscriptionId }) => {
    const sub = state.subscriptions.get(subscriptionId);
    if (sub?.channel.topic === config.readyTopic && !state.sawReadyTopic) {
      state.sawReadyTopic = true;
      state.client.getParameters([], "all");
    }
    if (state.ready && !state.paused) {
      state.paused = true;
      state.ws._socket.pause(); // never read again: the server's writes pile up
      emit({ event: "stalled" });
    }
  });
  setInterval(() => {}, 1000);
}

function disconnectMode(config) {
  const state = connect(config);
  let received = 0;
  state.client.on("message", ({ subscriptionId }) => {
    const sub = state.subscriptions.get(subscriptionId);
    if (sub?.channel.topic === config.readyTopic && !state.sawReadyTopic) {
      state.sawReadyTopic = true;
      state.client.getParameters([], "all");
    }
    if (state.ready && ++received === config.disconnectAfter) {
      state.ws.terminate(); // no close handshake: the connection just ends
      emitAndExit({ event: "result", received });
    }
  });
}

function main() {
  const [mode, configPath] = process.argv.slice(2);
  if (!mode || !configPath) {
    fail("usage: node client.js collect|stall|disconnect|scripts <config.json>");
  }
  const config = JSON.parse(fs.readFileSync(configPath, "utf8"));
  const modes = { collect: collectMode, stall: stallMode, disconnect: disconnectMode, scripts: scriptsMode };
  if (!(mode in modes)) {
    fail(`unknown mode ${mode}`);
  }
  modes[mode](config);
}

main();

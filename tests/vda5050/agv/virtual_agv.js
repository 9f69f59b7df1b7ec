#!/usr/bin/env node
// A third-party vehicle for the tests: vda-5050-lib's stock AgvController driving its stock
// VirtualAgvAdapter, speaking VDA 5050 2.0.0 over a real broker. Nothing of the library is changed;
// only its documented options are set.
//
// node virtual_agv.js --broker mqtt://127.0.0.1:PORT --manufacturer acme --serial tug-7 \
//     --x 6 --y 4 --theta 0 --map demo-warehouse [--interface uagv] [--speed 2] [--time-lapse 1]
//
// It prints one line, "ready", once it is connected (and its ONLINE connection message is out),
// and stops cleanly (OFFLINE) on SIGTERM or SIGINT.
"use strict";

const { AgvController, VirtualAgvAdapter } = require("vda-5050-lib");

function options(argv) {
    const out = {
        broker: undefined, manufacturer: "acme", serial: "tug-1", x: 0, y: 0, theta: 0,
        map: "local", interface: "uagv", speed: 2, timeLapse: 1, stateInterval: 1000,
    };
    const names = { "--time-lapse": "timeLapse", "--state-interval": "stateInterval" };
    for (let i = 2; i < argv.length; i += 2) {
        const key = names[argv[i]] || argv[i].replace(/^--/, "");
        if (!(key in out) || i + 1 >= argv.length) {
            throw new Error(`unknown or incomplete option ${argv[i]}`);
        }
        const value = argv[i + 1];
        out[key] = typeof out[key] === "number" ? Number(value) : value;
        if (typeof out[key] === "number" && !Number.isFinite(out[key])) {
            throw new Error(`${argv[i]} must be a number, got ${value}`);
        }
    }
    if (!out.broker) {
        throw new Error("--broker mqtt://HOST:PORT is required");
    }
    return out;
}

async function main() {
    const opt = options(process.argv);
    const controller = new AgvController(
        { manufacturer: opt.manufacturer, serialNumber: opt.serial },
        // Reconnect quickly: the tests restart the broker under the vehicle.
        { interfaceName: opt.interface, transport: { brokerUrl: opt.broker, reconnectPeriod: 500 }, vdaVersion: "2.0.0" },
        { agvAdapterType: VirtualAgvAdapter, publishStateInterval: opt.stateInterval },
        {
            initialPosition: { mapId: opt.map, x: opt.x, y: opt.y, theta: opt.theta, lastNodeId: "0" },
            vehicleSpeed: opt.speed,
            timeLapse: opt.timeLapse,
        },
    );
    await controller.start();
    process.stdout.write("ready\n");
    let stopping = false;
    const stop = async () => {
        if (stopping) {
            return;
        }
        stopping = true;
        try {
            await controller.stop();
        } finally {
            process.exit(0);
        }
    };
    process.on("SIGTERM", stop);
    process.on("SIGINT", stop);
}

main().catch(err => {
    process.stderr.write(`virtual_agv: ${err && err.stack ? err.stack : err}\n`);
    process.exit(2);
});
